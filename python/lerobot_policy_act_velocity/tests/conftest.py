"""Session fixtures: a dataset recorded by the Rust side, and two tiny lerobot-train runs.

Environment:
- ``TONAV_BIN``: the tonav example binary (default ``target/debug/examples/tonav``, built by
  ``python/test.sh`` with ``cargo build --profile test --workspace --all-features
  --examples``). Missing binary: the tests that need the dataset fail, or skip when
  ``TONAV_ALLOW_SKIP=1``.
- ``TONAV_DATASET``: an already recorded tonav dataset directory to use instead of
  recording one (it must be what ``tonav teleop ... --record`` wrote).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

from helpers import REPO, TrainRun, run_train  # noqa: E402

DEFAULT_BIN = REPO / "target" / "debug" / "examples" / "tonav"


def pytest_report_header(config):
    return f"TONAV_BIN={os.environ.get('TONAV_BIN', DEFAULT_BIN)}"


@pytest.fixture(scope="session")
def rust_dataset(tmp_path_factory) -> Path:
    """``tonav teleop --master sim --follower sim --task drawer --record DIR --episodes 2``."""
    given = os.environ.get("TONAV_DATASET")
    if given:
        return Path(given).resolve()
    binary = Path(os.environ.get("TONAV_BIN", DEFAULT_BIN))
    if not binary.is_file():
        message = (
            f"the tonav binary {binary} does not exist: build it with `cargo build --profile test "
            "--workspace --all-features --examples` (python/test.sh does) or point TONAV_BIN at it"
        )
        if os.environ.get("TONAV_ALLOW_SKIP") == "1":
            pytest.skip(message)
        pytest.fail(message + " (set TONAV_ALLOW_SKIP=1 to skip instead)")
    out = tmp_path_factory.mktemp("tonav_record")
    cmd = [str(binary), "teleop", "--master", "sim", "--follower", "sim", "--task", "drawer"]
    cmd += ["--record", str(out), "--episodes", "2"]
    start = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, f"{' '.join(cmd)} failed:\n{proc.stdout}\n{proc.stderr}"
    root = out / "drawer"
    assert (root / "meta" / "info.json").is_file(), f"no dataset at {root}: {sorted(out.iterdir())}"
    info = json.loads((root / "meta" / "info.json").read_text())
    assert info["total_episodes"] == 2, info
    print(f"recorded {root} in {time.perf_counter() - start:.1f} s ({info['total_frames']} frames)")
    return root


@pytest.fixture(scope="session")
def velocity_run(rust_dataset, tmp_path_factory) -> TrainRun:
    run = run_train(rust_dataset, tmp_path_factory.mktemp("train") / "velocity")
    assert run.returncode == 0, run.log[-6000:]
    return run


@pytest.fixture(scope="session")
def position_run(rust_dataset, tmp_path_factory) -> TrainRun:
    run = run_train(
        rust_dataset, tmp_path_factory.mktemp("train") / "position", "--policy.use_velocity_head=false"
    )
    assert run.returncode == 0, run.log[-6000:]
    return run
