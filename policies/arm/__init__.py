"""Arm planning: the trajectory diffusion planner, the BC baseline, their guidance, planners and training."""
