"""Velocity labels: one rule for the Rust and the Python side.

Per frame: the recorded ``action.velocity`` where the dataset has that feature (every
tonav-recorded dataset does: the master's velocity). Otherwise forward differences of
``action`` at the dataset's fps::

    v_k = (a_(k+1) - a_k) * fps        for k < n - 1
    v_(n-1) = v_(n-2)                  (the last frame repeats the previous label)
    v_0 = 0                            for a one-frame episode

Over an action chunk (the training fallback, :func:`chunk_velocity_labels`) the same rule
is applied to the chunk's steps: a step whose successor is outside the chunk *or padding
past the episode end* repeats the previous step's difference. Inside an episode this
equals the per-frame rule except at the chunk's last step, where the chunk does not hold
``a_(k+1)`` and the previous difference is repeated instead.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor


def frame_velocity_labels(actions: np.ndarray, fps: float) -> np.ndarray:
    """Per-frame labels of one episode, ``actions`` (frames, joints) -> (frames, joints)."""
    a = np.asarray(actions, dtype=np.float64)
    if a.ndim != 2:
        raise ValueError(f"actions must be (frames, joints), got shape {a.shape}")
    if not fps > 0:
        raise ValueError(f"fps must be > 0, got {fps}")
    v = np.zeros_like(a)
    if a.shape[0] >= 2:
        v[:-1] = (a[1:] - a[:-1]) * fps
        v[-1] = v[-2]
    return v


def chunk_velocity_labels(actions: Tensor, is_pad: Tensor | None, fps: float) -> Tensor:
    """Finite-difference labels over chunks, ``actions`` (batch, steps, joints) in physical
    units, ``is_pad`` (batch, steps) or None -> (batch, steps, joints).

    Step h gets ``(a_(h+1) - a_h) * fps`` when h+1 is in the chunk and not padding, else
    the label of step h-1 (0 for h = 0). Padded steps get a value too; the loss masks them.
    """
    if actions.ndim != 3:
        raise ValueError(f"actions must be (batch, steps, joints), got {tuple(actions.shape)}")
    if not fps > 0:
        raise ValueError(f"fps must be > 0, got {fps}")
    batch, steps, _ = actions.shape
    labels = torch.zeros_like(actions)
    if steps < 2:
        return labels
    diff = (actions[:, 1:] - actions[:, :-1]) * fps  # (batch, steps - 1, joints)
    if is_pad is None:
        next_valid = torch.ones((batch, steps - 1), dtype=torch.bool, device=actions.device)
    else:
        next_valid = ~is_pad[:, 1:].to(torch.bool)
    previous = torch.zeros_like(actions[:, 0])
    for h in range(steps):
        if h < steps - 1:
            current = torch.where(next_valid[:, h, None], diff[:, h], previous)
        else:
            current = previous
        labels[:, h] = current
        previous = current
    return labels


def velocity_stats(velocities: np.ndarray) -> dict[str, np.ndarray]:
    """LeRobot-style stats (min, max, mean, std, count, q01, q10, q50, q90, q99) of
    ``velocities`` (frames, joints), for the finite-difference fallback."""
    v = np.asarray(velocities, dtype=np.float64)
    if v.ndim != 2 or v.shape[0] == 0:
        raise ValueError(f"velocities must be a non-empty (frames, joints) array, got {v.shape}")
    stats: dict[str, np.ndarray] = {
        "min": v.min(axis=0),
        "max": v.max(axis=0),
        "mean": v.mean(axis=0),
        "std": v.std(axis=0),
        "count": np.array([v.shape[0]]),
    }
    for q in (1, 10, 50, 90, 99):
        stats[f"q{q:02d}"] = np.quantile(v, q / 100.0, axis=0)
    return stats
