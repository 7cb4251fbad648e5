"""TorchRL's ``CSVLogger`` with videos written as MP4 by imageio-ffmpeg.

``CSVLogger(video_format="mp4")`` encodes with torchcodec, which is not a dependency (it
needs FFmpeg libraries of the system and a build matching torch). This logger keeps every
other behaviour of ``CSVLogger`` and writes ``log_video`` as
``LOG_DIR/EXP_NAME/videos/TAG_STEP.mp4`` (beside the scalars) through the FFmpeg binary that imageio-ffmpeg ships, so a
``VideoRecorder(logger, tag=...)`` transform records playable MP4 files anywhere the
harness installs.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from torchrl.record.loggers import CSVLogger

from harness.sim.render import write_video


class MP4CSVLogger(CSVLogger):
    def __init__(self, exp_name: str, log_dir: str | None = None, video_fps: int = 20, **kwargs):
        super().__init__(exp_name, log_dir=log_dir, video_fps=video_fps, **kwargs)
        self._fps = video_fps
        self._videos: dict[str, int] = {}

    def log_video(self, name: str, video: torch.Tensor, step: int | None = None, **kwargs) -> Path:
        """``video`` is (T, C, H, W) or (N, T, C, H, W), uint8 or floats in [0, 1] (C = 1 or 3)."""
        v = torch.as_tensor(video).detach().cpu()
        if v.dim() == 5:
            v = v.flatten(0, 1)
        if v.dim() != 4 or v.shape[1] not in (1, 3):
            raise ValueError(f"video of shape {tuple(video.shape)}: expected (T, C, H, W) or (N, T, C, H, W)")
        if v.dtype != torch.uint8:
            v = (v.float().clamp(0, 1) * 255).round().to(torch.uint8)
        frames = v.permute(0, 2, 3, 1).expand(-1, -1, -1, 3).numpy()
        if step is None:
            step = self._videos.get(name, 0)
            self._videos[name] = step + 1
        path = Path(self.experiment.log_dir) / "videos" / f"{name}_{step}.mp4"
        return write_video(path, [np.ascontiguousarray(f) for f in frames], fps=kwargs.get("fps", self._fps))
