#!/usr/bin/env python3
"""Open a TONAV-recorded dataset with LeRobot's own loader and read frames back.

Usage (Python >= 3.12, `pip install "lerobot[dataset]==0.6.1"`):

    python tonav-dataset/scripts/check_dataset.py /path/to/dataset [--frames 5]

Checks that `lerobot.datasets.LeRobotDataset` opens the folder offline, that the frame
and episode counts agree with meta/info.json, that every frame carries
observation.state, action, action.velocity (7 floats each) and the camera image
(3 x H x W float in [0, 1]), that `index` runs 0..N-1 and `frame_index` restarts at 0 in
every episode, that the metadata (tasks, stats) loads, and that ACT-style chunks of
`action` / `action.velocity` (delta timestamps) load. Exits non-zero on a failure.
"""

import argparse
import json
import sys
from pathlib import Path


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("root", type=Path)
    parser.add_argument("--frames", type=int, default=3, help="frames to print")
    parser.add_argument("--chunk", type=int, default=30, help="action chunk to query (ACT's H)")
    args = parser.parse_args()

    import lerobot
    import torch
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    info = json.loads((args.root / "meta/info.json").read_text())
    print(f"lerobot {lerobot.__version__}, torch {torch.__version__}")
    ds = LeRobotDataset(repo_id="tonav/local", root=args.root)
    print(f"opened {args.root}: {ds.num_episodes} episodes, {ds.num_frames} frames, fps {ds.fps}")
    print(f"features: {sorted(ds.features)}")
    print(f"camera keys: {ds.meta.camera_keys}, tasks: {list(ds.meta.tasks.index)}")
    failures = []
    if ds.num_episodes != info["total_episodes"] or ds.num_frames != info["total_frames"]:
        failures.append("episode / frame counts differ from info.json")
    for key in ("observation.state", "action", "action.velocity"):
        if key not in ds.meta.stats:
            failures.append(f"no stats for {key}")
    last_episode, expected_frame = -1, 0
    for i in range(len(ds)):
        item = ds[i]
        ep = int(item["episode_index"])
        if ep != last_episode:
            last_episode, expected_frame = ep, 0
        if int(item["index"]) != i or int(item["frame_index"]) != expected_frame:
            failures.append(f"frame {i}: index {int(item['index'])}, frame_index {int(item['frame_index'])}")
            break
        expected_frame += 1
        for key in ("observation.state", "action", "action.velocity"):
            if tuple(item[key].shape) != (7,) or not torch.isfinite(item[key]).all():
                failures.append(f"frame {i}: {key} {item[key]}")
        for cam in ds.meta.camera_keys:
            img = item[cam]
            h, w = info["features"][cam]["shape"][:2]
            if tuple(img.shape) != (3, h, w) or img.min() < 0 or img.max() > 1:
                failures.append(f"frame {i}: {cam} shape {tuple(img.shape)}")
        if i < args.frames:
            cams = {c: tuple(item[c].shape) for c in ds.meta.camera_keys}
            print(
                f"frame {i}: ep {ep} t={float(item['timestamp']):.4f} s task={item['task']!r}\n"
                f"  state    {[round(x, 4) for x in item['observation.state'].tolist()]}\n"
                f"  action   {[round(x, 4) for x in item['action'].tolist()]}\n"
                f"  velocity {[round(x, 4) for x in item['action.velocity'].tolist()]}\n"
                f"  images   {cams}"
            )
        if failures:
            break
    if failures:
        print("FAILED:", *failures, sep="\n  ")
        return 1
    # The training access pattern: action / action.velocity chunks by delta timestamps.
    deltas = [i / ds.fps for i in range(args.chunk)]
    chunked = LeRobotDataset(
        repo_id="tonav/local", root=args.root, delta_timestamps={"action": deltas, "action.velocity": deltas}
    )
    item = chunked[len(chunked) // 2]
    shapes = (tuple(item["action"].shape), tuple(item["action.velocity"].shape))
    if shapes != ((args.chunk, 7), (args.chunk, 7)):
        print(f"FAILED: chunk shapes {shapes}")
        return 1
    print(f"chunks of {args.chunk}: action {shapes[0]}, action.velocity {shapes[1]}")
    print(f"OK: read all {len(ds)} frames back through LeRobotDataset")
    return 0


if __name__ == "__main__":
    sys.exit(main())
