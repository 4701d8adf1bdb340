"""`python -m experiments.active`: the active-selection evaluation (`experiments.active.run`)."""

from experiments.active.run import main

if __name__ == "__main__":  # not when a spawned worker process imports it as __mp_main__
    main()
