"""Grasp generation: the SceneDiffuser grasp DDPM, the cVAE baseline, their guidance, generators and training."""
