#!/usr/bin/env python3
"""Writes the loss fixture shared by the Python and the Rust tests:
``tonav-policy/tests/loss_fixture.json`` (or the path given as the first argument).

Usage: python make_loss_fixture.py [OUT.json]

Cases: batch 2-3, 5 steps, 3 joints, with and without padding, with and without a CVAE
posterior, non-default weights in one; values from seeded numpy (float64). ``expected`` is
computed by ``lerobot_policy_act_velocity.losses.policy_loss`` in float64. Arrays are flat,
row-major: chunks ``[batch][step][joint]``, ``is_pad`` ``[batch][step]`` (or null), the
posterior ``[batch][latent]`` (empty without one).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import torch

from lerobot_policy_act_velocity.losses import policy_loss

DEFAULT_OUT = Path(__file__).resolve().parents[3] / "tonav-policy" / "tests" / "loss_fixture.json"
DEFAULT_WEIGHTS = {"velocity": 0.1, "consistency": 0.1, "kl": 10.0, "dt_s": 1.0 / 30.0}


def make_case(name, seed, batch, pad_lengths, latent, weights):
    """``pad_lengths[b]``: padded steps at the end of row b (None: no is_pad at all)."""
    steps, joints = 5, 3
    rng = np.random.default_rng(seed)
    shape = (batch, steps, joints)
    dt = weights["dt_s"]
    # Positions along a smooth-ish path, velocities near their slopes plus noise, so the
    # consistency residuals are of the size training sees.
    label_position = np.cumsum(rng.normal(0.0, 0.05, shape), axis=1) + rng.uniform(-1, 1, (batch, 1, joints))
    predicted_position = label_position + rng.normal(0.0, 0.02, shape)
    label_velocity = rng.normal(0.0, 1.0, shape)
    slope = np.diff(predicted_position, axis=1, append=predicted_position[:, -1:]) / dt
    predicted_velocity = slope + rng.normal(0.0, 0.5, shape)
    if pad_lengths is None:
        is_pad = None
    else:
        is_pad = np.zeros((batch, steps), dtype=bool)
        for b, n in enumerate(pad_lengths):
            if n:
                is_pad[b, steps - n :] = True
    if latent:
        mu = rng.normal(0.0, 0.5, (batch, latent))
        log_sigma_x2 = rng.normal(-0.5, 0.3, (batch, latent))
    else:
        mu = log_sigma_x2 = np.zeros((0,))

    def t(x):
        return torch.from_numpy(np.asarray(x, dtype=np.float64))

    terms = policy_loss(
        t(predicted_position),
        t(predicted_velocity),
        t(label_position),
        t(label_velocity),
        None if is_pad is None else torch.from_numpy(is_pad),
        t(mu) if latent else None,
        t(log_sigma_x2) if latent else None,
        velocity=weights["velocity"],
        consistency=weights["consistency"],
        kl=weights["kl"],
        dt_s=weights["dt_s"],
    )
    return {
        "name": name,
        "shape": {"batch": batch, "steps": steps, "joints": joints},
        "predicted_position": predicted_position.ravel().tolist(),
        "predicted_velocity": predicted_velocity.ravel().tolist(),
        "label_position": label_position.ravel().tolist(),
        "label_velocity": label_velocity.ravel().tolist(),
        "is_pad": None if is_pad is None else is_pad.ravel().tolist(),
        "mu": np.asarray(mu).ravel().tolist(),
        "log_sigma_x2": np.asarray(log_sigma_x2).ravel().tolist(),
        "weights": dict(weights),
        "expected": {
            "position": terms.position.item(),
            "velocity": terms.velocity.item(),
            "consistency": terms.consistency.item(),
            "kl": terms.kl.item(),
            "total": terms.total.item(),
        },
    }


def fixture() -> dict:
    custom = {"velocity": 0.5, "consistency": 0.25, "kl": 2.0, "dt_s": 0.05}
    cases = [
        make_case("no_padding_posterior", 1, 2, None, 4, DEFAULT_WEIGHTS),
        make_case("padding_posterior", 2, 3, [0, 2, 4], 4, DEFAULT_WEIGHTS),
        make_case("padding_no_posterior", 3, 2, [1, 0], 0, DEFAULT_WEIGHTS),
        make_case("custom_weights_padding_posterior", 4, 3, [0, 3, 1], 2, custom),
        make_case("fully_padded_row_no_posterior", 5, 2, [5, 0], 0, custom),
    ]
    return {
        "description": (
            "L = L_pos + velocity*L_vel + consistency*L_con + kl*L_KL (tonav-policy/src/losses.rs, "
            "python/lerobot_policy_act_velocity/src/lerobot_policy_act_velocity/losses.py); written by "
            "python/lerobot_policy_act_velocity/scripts/make_loss_fixture.py; flat row-major arrays"
        ),
        "cases": cases,
    }


def main() -> None:
    out = Path(sys.argv[1]) if len(sys.argv) > 1 else DEFAULT_OUT
    out.write_text(json.dumps(fixture(), indent=1) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
