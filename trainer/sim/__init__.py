"""Simulation: the MetaWorld and locomotion environments with the paper's changes, and the
off-screen renderer that turns stored simulator states into clips."""
