"""Every processed scan's particle poses and parent slots: the ancestry behind each path."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch

from slam_ann.trajectory import Trajectory


@dataclass
class History:
    """Per processed scan: its stamp and reading index, ``poses`` each ``(K, N, 3)`` on the
    filter's device, and ``parents`` each ``(K, N)``, the slot each particle was resampled from
    at that scan (the identity where the trial did not resample)."""

    stamps: list[float] = field(default_factory=list)
    frames: list[int] = field(default_factory=list)
    poses: list[torch.Tensor] = field(default_factory=list)
    parents: list[torch.Tensor] = field(default_factory=list)

    def on_cpu(self) -> tuple[np.ndarray, np.ndarray]:
        """``(T, K, N, 3)`` poses and ``(T, K, N)`` parents as numpy, in one copy each."""
        return (
            torch.stack(self.poses).cpu().numpy(),
            torch.stack(self.parents).cpu().numpy(),
        )

    def trajectory(self, trial: int, particle: int) -> Trajectory:
        """One particle's ancestry as poses at every processed scan (oldest first)."""
        all_poses, parents = self.on_cpu()
        # Walk the ancestry from the last processed scan back to the first: a particle's pose
        # at scan t belongs to the slot it descends from there, not to its own slot.
        n = int(particle)
        poses = []
        for t in range(len(self.poses) - 1, -1, -1):
            poses.append(all_poses[t, trial, n])
            n = int(parents[t, trial, n])
        return Trajectory(np.array(self.stamps), np.array(poses[::-1]))
