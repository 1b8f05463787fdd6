"""A real SIGINT to ``tonav teleop --record`` (the Rust binary): it exits non-zero soon
after, and the dataset opens in LeRobot holding every episode the command reported as
recorded, each whole."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time
from pathlib import Path

import pytest

from conftest import DEFAULT_BIN


def test_sigint_during_a_recording_keeps_every_recorded_episode(tmp_path: Path) -> None:
    binary = Path(os.environ.get("TONAV_BIN", DEFAULT_BIN))
    if not binary.is_file():
        pytest.fail(f"the tonav binary {binary} does not exist (python/test.sh builds it)")
    cmd = [str(binary), "teleop", "--task", "drawer", "--episodes", "20", "--record", str(tmp_path)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    assert proc.stdout is not None
    recorded = 0
    interrupted_at = None
    lines = []
    for line in proc.stdout:
        lines.append(line.rstrip())
        if "recorded episode" in line:
            recorded += 1
            if interrupted_at is None:
                # Into the next episode, then Ctrl-C.
                time.sleep(0.7)
                proc.send_signal(signal.SIGINT)
                interrupted_at = time.monotonic()
    returncode = proc.wait(timeout=120)
    assert interrupted_at is not None, "no episode was recorded:\n" + "\n".join(lines)
    stopped_after_s = time.monotonic() - interrupted_at
    assert returncode != 0, "exit 0 after SIGINT:\n" + "\n".join(lines)
    assert stopped_after_s < 10.0, stopped_after_s
    root = tmp_path / "drawer"
    info = json.loads((root / "meta" / "info.json").read_text())
    assert info["total_episodes"] == recorded, (info, lines)

    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    dataset = LeRobotDataset(repo_id="tonav/sigint", root=root)
    assert dataset.num_episodes == recorded
    assert dataset.num_frames == info["total_frames"] > 0
    dataset[dataset.num_frames - 1]  # the last frame of the last episode reads
