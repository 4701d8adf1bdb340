"""`python -m experiments.repro`: the reproduction (`experiments.repro.run`)."""

from experiments.repro.run import main

main()
