"""Environments, behaviour data, rendering, oracle labellers and the training algorithms."""
