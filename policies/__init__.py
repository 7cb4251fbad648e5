"""Grasp generators and baselines as TensorDict modules: the SceneDiffuser DDPM and the cVAE.

They depend only on ``harness.api`` (a test parses every import). Kept apart, as in
diffusion_policy:

    model     networks (PointNet tokens, the pose denoiser), grasp_diffusion, cvae;
              diffusion (schedules, posterior, DDPM/DDIM samplers, the guidance hook);
              kinematics (torch FK of either hand from its MJCF); guidance (phi_o and the
              extra terms)
    policy    generate (DiffusionGenerator, CVAEGenerator, write_grasps, GeneratorModule);
              shipped (the checkpoints in policies/checkpoints/ and their tuned settings)
    training  train (``python -m policies.train``), data, checkpoint
"""
