#!/usr/bin/env python3
"""Reference chunk of a checkpoint, for the Rust forward's parity test.

Usage: reference_chunk.py CHECKPOINT_DIR OUT.json [--seed S]

CHECKPOINT_DIR is a ``pretrained_model/`` directory (``act_velocity``, or plain ``act``).
Loads it offline (``pretrained_backbone_weights`` forced to None, so torchvision downloads
nothing; the saved weights replace the backbone anyway), builds a deterministic observation
from a seeded numpy RNG (state: ``state_dim`` values in [-1, 1] rad; each camera: a
[3, H, W] float32 image in [0, 1]; an environment state: ``env_dim`` values in [0, 1]),
runs the saved preprocessor -> the model in eval mode
(zero latent) -> the saved postprocessor for positions, and unnormalises velocities with
the ``action.velocity`` stats of ``policy_postprocessor_step_0_unnormalizer_processor``
under the ACTION normalisation mode. Writes::

    {"state": [..], "env_state": [..] | null, "images": {"<camera key>": [flat CHW floats]},
     "positions": [[chunk][action_dim]], "velocities": [[chunk][action_dim]] | null,
     "velocity_source": "head" | "finite_difference"}

(velocities null and source "finite_difference" for a checkpoint without a velocity head).
Values are float32 printed as Python floats (repr, exact).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

import lerobot_policy_act_velocity  # noqa: F401  (registers act_velocity)
from lerobot.configs.policies import PreTrainedConfig
from lerobot.configs.types import FeatureType
from lerobot.policies.factory import get_policy_class, make_pre_post_processors
from lerobot.processor.normalize_processor import UnnormalizerProcessorStep
from lerobot_policy_act_velocity.modeling_act_velocity import ACTVelocityPolicy

from lerobot_policy_act_velocity.features import ACTION_VELOCITY


def load(checkpoint: Path):
    config = PreTrainedConfig.from_pretrained(checkpoint)
    config.pretrained_backbone_weights = None
    config.device = "cpu"
    policy = get_policy_class(config.type).from_pretrained(checkpoint, config=config)
    policy.eval()
    pre, post = make_pre_post_processors(config, pretrained_path=str(checkpoint))
    return config, policy, pre, post


def observation(config, seed: int) -> tuple[np.ndarray, np.ndarray | None, dict[str, np.ndarray]]:
    rng = np.random.default_rng(seed)
    state_dim = config.robot_state_feature.shape[0]
    state = rng.uniform(-1.0, 1.0, state_dim).astype(np.float32)
    env = None
    if config.env_state_feature is not None:
        env = rng.random(config.env_state_feature.shape[0], dtype=np.float32)
    images = {}
    for key, ft in config.image_features.items():
        images[key] = rng.random(tuple(ft.shape), dtype=np.float32)
    return state, env, images


def reference(checkpoint: Path, seed: int = 0) -> dict:
    config, policy, pre, post = load(checkpoint)
    state, env, images = observation(config, seed)
    batch = {"observation.state": torch.from_numpy(state.copy())}
    if env is not None:
        batch["observation.environment_state"] = torch.from_numpy(env.copy())
    batch.update({k: torch.from_numpy(v.copy()) for k, v in images.items()})
    batch = pre(batch)
    with torch.no_grad():
        if isinstance(policy, ACTVelocityPolicy):
            positions_norm, velocities_norm = policy.predict_action_velocity_chunk(batch)
        else:
            positions_norm, velocities_norm = policy.predict_action_chunk(batch), None
        positions = post(positions_norm)[0]
        velocities = None
        if velocities_norm is not None:
            unnorm = next(s for s in post.steps if isinstance(s, UnnormalizerProcessorStep))
            if ACTION_VELOCITY not in unnorm._tensor_stats:
                raise SystemExit(f"{checkpoint}: the unnormalizer holds no '{ACTION_VELOCITY}' stats")
            velocities = unnorm._apply_transform(
                velocities_norm, ACTION_VELOCITY, FeatureType.ACTION, inverse=True
            )[0]

    def rows(t: torch.Tensor) -> list[list[float]]:
        return [[float(x) for x in row] for row in t.to(torch.float32).cpu().numpy()]

    return {
        "checkpoint": str(checkpoint),
        "seed": seed,
        "state": [float(x) for x in state],
        "env_state": None if env is None else [float(x) for x in env],
        "images": {k: [float(x) for x in v.ravel()] for k, v in images.items()},
        "positions": rows(positions),
        "velocities": None if velocities is None else rows(velocities),
        "velocity_source": "finite_difference" if velocities is None else "head",
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("checkpoint", type=Path, help="pretrained_model/ directory")
    parser.add_argument("out", type=Path, help="output JSON file")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    result = reference(args.checkpoint, args.seed)
    args.out.write_text(json.dumps(result) + "\n")
    print(
        f"wrote {args.out}: chunk {len(result['positions'])} x {len(result['positions'][0])}, "
        f"velocity_source {result['velocity_source']}"
    )


if __name__ == "__main__":
    main()
