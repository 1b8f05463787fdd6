"""``scripts/table2.sh`` (issue 16's record -> train -> evaluate pipeline) end to end at a
tiny size: two demonstrations per mode, two training steps per policy, one evaluation seed,
on the drawer, with the default observation (the camera's RGB-D thumbnail). It checks the pipeline's plumbing and outputs, not the policies' quality
(the README's Table II comes from the full-size run)."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

from conftest import DEFAULT_BIN
from helpers import REPO


def test_table2_script_records_trains_and_evaluates(tmp_path: Path) -> None:
    binary = Path(os.environ.get("TONAV_BIN", DEFAULT_BIN))
    assert binary.is_file(), f"{binary} does not exist (python/test.sh builds it)"
    out = tmp_path / "table2"
    env = dict(
        os.environ,
        TONAV_BIN=str(binary),
        TONAV_VENV=str(Path(sys.executable).parent.parent),
        TASKS="drawer",
        VARIANTS="act_velocity:coupled act:position_only",
        EPISODES="2",
        STEPS="2",
        BATCH="2",
        SEEDS="1",
    )
    proc = subprocess.run(
        ["bash", str(REPO / "scripts" / "table2.sh"), str(out)],
        capture_output=True,
        text=True,
        env=env,
        timeout=1800,
    )
    assert proc.returncode == 0, proc.stdout[-4000:] + proc.stderr[-4000:]
    rows = list(csv.DictReader((out / "table2.csv").open()))
    assert [(r["policy"], r["demonstrations"]) for r in rows] == [
        ("act_velocity", "coupled"),
        ("act", "position_only"),
    ]
    for r in rows:
        assert r["task"] == "drawer" and r["seeds"] == "1" and r["steps"] == "2"
        assert r["observation"] == "thumbnail"
        ckpt = out / "drawer" / f"{r['policy']}-{r['demonstrations']}" / "checkpoints" / "last" / "pretrained_model"
        inputs = json.loads((ckpt / "config.json").read_text())["input_features"]
        assert set(inputs) == {"observation.state", "observation.environment_state"}, inputs
        assert int(r["chunks_submitted"]) > 0
        (report,) = json.loads((out / "drawer" / f"{r['policy']}-{r['demonstrations']}.eval.json").read_text())
        assert report["summary"]["successes"] == int(r["successes"])
        assert (out / "drawer" / f"trace-{r['policy']}-{r['demonstrations']}" / "drawer_seed1000000.csv").is_file()
    summary = (out / "table2.md").read_text()
    assert "| action-velocity | velocity-coupled |" in summary and "| ACT | position-only |" in summary, summary
    for mode in ("coupled", "position_only"):
        info = json.loads((out / "drawer" / f"demos-{mode}" / "drawer" / "meta" / "info.json").read_text())
        assert info["total_episodes"] == 2 and info["tonav_teleop_mode"] == mode and info["tonav_task"] == "drawer"
    # A second run reuses the datasets and the trained checkpoints: no training again.
    again = subprocess.run(
        ["bash", str(REPO / "scripts" / "table2.sh"), str(out)],
        capture_output=True,
        text=True,
        env=env,
        timeout=1800,
    )
    assert again.returncode == 0, again.stdout[-4000:] + again.stderr[-4000:]
    assert "training" not in again.stdout and "recording" not in again.stdout, again.stdout
