"""`python -m experiments.active`: the active-selection evaluation (`experiments.active.run`)."""

from experiments.active.run import main

main()
