"""Generators and baselines as TensorDict modules (SceneDiffuser DDPM, cVAE, copy).

They depend only on ``harness``'s public API: the contracts of ``harness.contract`` (grasp
files, TensorDict keys) and the hand descriptions of ``harness.handmodel`` (joint order,
limits, MJCF, collision geometry). Built so far: ``policies.kinematics``, a differentiable
forward kinematics of either hand in torch, checked against ``mj_kinematics``; and
``policies.diffusion``, the DDPM process (linear and cosine schedules, posterior, DDPM and
DDIM samplers with a guidance hook), checked against closed forms and an oracle;
``policies.networks`` (the PointNet object encoder, the cross-attention pose denoiser and
its concatenated-token variant), ``policies.grasp_diffusion`` (the model), ``policies.data``,
``policies.checkpoint`` and ``policies.train`` (seeded, resumable training with a loss log:
``python -m policies.train --data GRASPS.npz --out CKPT``).
"""
