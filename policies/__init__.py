"""Generators and baselines as TensorDict modules (SceneDiffuser DDPM, cVAE, BC, L2).

They depend only on ``harness``'s public contract (``harness.contract``).
"""
