"""Shared by both tasks: the diffusion core, networks, kinematics, the training loop and checkpoints."""
