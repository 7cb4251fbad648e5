"""The learned models: grasp generators and arm planners, with their training.

They build on ``harness.api`` alone (a test parses every import), and reach the benchmark
through harness's registry: ``policies.shipped`` holds the factories that this project's
``pyproject.toml`` registers, like any other package's plug-ins. By role, as in diffusion_policy:

    common/     the diffusion core (schedules, DDPM/DDIM samplers, the guidance hook), the
                networks (PointNet tokens, denoisers), torch kinematics of the hands and the
                arm, the training loop, checkpoints
    grasp/      the SceneDiffuser grasp DDPM and the cVAE baseline (models, build), their data,
                guidance, refinement, the generators, and training (``python -m policies.grasp.train``)
    arm/        the trajectory diffusion planner and the BC baseline (models, build), their
                data, guidance, the planners, and training (``python -m policies.arm.train``)
    shipped     the shipped checkpoints (``checkpoints/``), their tuned settings
                (``checkpoints/defaults.json``) and the registered factories
"""
