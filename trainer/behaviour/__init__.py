"""Behaviour data: the policies that act (scripted expert levels, SAC checkpoints), their
training and calibration, rollouts with simulator state, segments and dataset folders."""
