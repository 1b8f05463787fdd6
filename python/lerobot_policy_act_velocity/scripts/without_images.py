#!/usr/bin/env python3
"""A copy of a ``tonav teleop --thumbnail`` dataset without its camera images.

Usage: without_images.py SRC DST

A policy trained on the copy sees the scene through ``observation.environment_state`` (the
camera's RGB-D thumbnail) only: LeRobot's ACT then has no image backbone, and with
``TONAV_CACHE_FRAMES=1`` (see ``lerobot_policy_act_velocity.patches``) its frames are kept in
memory, which together make a training step ~15x cheaper on a CPU. The images are removed
with LeRobot's own ``remove_feature``; tonav's keys of ``meta/info.json`` (``tonav_task``,
``tonav_teleop_mode``) and ``meta/tonav_episodes.jsonl``, which LeRobot does not copy, are
carried over, so that ``tonav eval`` still checks a checkpoint's task. SRC is left as it is;
DST must not exist.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path

from lerobot.datasets import LeRobotDataset
from lerobot.datasets.dataset_tools import remove_feature

ENVIRONMENT_STATE = "observation.environment_state"
EPISODES_FILE = Path("meta") / "tonav_episodes.jsonl"


def without_images(src: Path, dst: Path) -> Path:
    """Writes the copy of ``src`` at ``dst`` and returns ``dst``."""
    if dst.exists():
        raise SystemExit(f"{dst} exists: choose a new directory")
    info = json.loads((src / "meta" / "info.json").read_text())
    features = info["features"]
    if ENVIRONMENT_STATE not in features:
        raise SystemExit(
            f"{src} has no '{ENVIRONMENT_STATE}': without its images a policy would see nothing "
            "of the scene (record it with `tonav teleop --thumbnail`)"
        )
    cameras = [k for k, ft in features.items() if ft.get("dtype") in ("image", "video")]
    if not cameras:
        raise SystemExit(f"{src} has no camera feature to remove")
    dataset = LeRobotDataset(f"local/{src.name}", root=src)
    remove_feature(dataset, feature_names=cameras, output_dir=dst, repo_id=f"local/{dst.name}")
    out_info_path = dst / "meta" / "info.json"
    out_info = json.loads(out_info_path.read_text())
    for key, value in info.items():
        if key.startswith("tonav_"):
            out_info[key] = value
    out_info_path.write_text(json.dumps(out_info, indent=4))
    if (src / EPISODES_FILE).is_file():
        shutil.copyfile(src / EPISODES_FILE, dst / EPISODES_FILE)
    return dst


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("src", type=Path, help="a LeRobot v3 dataset recorded with --thumbnail")
    parser.add_argument("dst", type=Path, help="the new dataset's root (must not exist)")
    args = parser.parse_args()
    out = without_images(args.src, args.dst)
    print(f"wrote {out} (without images)", file=sys.stderr)


if __name__ == "__main__":
    main()
