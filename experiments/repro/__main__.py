"""`python -m experiments.repro`: the reproduction (`experiments.repro.run`)."""

from experiments.repro.run import main

if __name__ == "__main__":  # not when a spawned worker process imports it as __mp_main__
    main()
