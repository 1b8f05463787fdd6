"""The whole loop with stock tools, Rust on both ends: a dataset recorded by `tonav teleop`,
trained by `lerobot-train` (plain ACT, and this plugin's act_velocity), and the checkpoint run
by the Rust side unchanged: `tonav sim --policy DIR` and the ACT engine's parity against
PyTorch on a trained checkpoint.

Environment: ``TONAV_BIN`` (see conftest.py) and ``TONAV_ACT_BIN``, the ACT engine's example
(default ``target/debug/examples/act``, built by ``python/test.sh``).
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import DEFAULT_BIN
from helpers import REPO, TINY_POLICY, TrainRun, lerobot_train_command, reference_chunk

DEFAULT_ACT_BIN = REPO / "target" / "debug" / "examples" / "act"
PARITY_TOLERANCE = 1e-4


def binary(env: str, default: Path) -> Path:
    path = Path(os.environ.get(env, default))
    if not path.is_file():
        message = f"{path} does not exist: build it with `cargo build --profile test --workspace --all-features --examples` or set {env}"
        if os.environ.get("TONAV_ALLOW_SKIP") == "1":
            pytest.skip(message)
        pytest.fail(message)
    return path


def train(dataset: Path, out: Path, policy_type: str, steps: int, *extra: str, env_extra=None) -> TrainRun:
    """Stock `lerobot-train`, CPU, offline, the tests' tiny transformer (``env_extra``: more
    environment variables)."""
    import time

    cmd = [
        *lerobot_train_command(),
        f"--policy.type={policy_type}",
        f"--dataset.repo_id=local/{dataset.name}",
        f"--dataset.root={dataset}",
        "--policy.device=cpu",
        "--policy.push_to_hub=false",
        "--policy.pretrained_backbone_weights=null",
        "--wandb.enable=false",
        "--num_workers=0",
        "--batch_size=4",
        f"--steps={steps}",
        f"--save_freq={steps}",
        f"--log_freq={max(1, steps // 4)}",
        f"--output_dir={out}",
        *TINY_POLICY,
        *extra,
    ]
    env = dict(os.environ, HF_HUB_OFFLINE="1", HF_DATASETS_OFFLINE="1", **(env_extra or {}))
    start = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=1800)
    run = TrainRun(out, proc.returncode, proc.stdout + proc.stderr, time.perf_counter() - start)
    assert run.returncode == 0, f"{' '.join(cmd)}\n{run.log[-6000:]}"
    return run


@pytest.fixture(scope="session")
def plain_act_run(rust_dataset, tmp_path_factory) -> TrainRun:
    # LeRobot's own ACT; its config lists `action.velocity` among the outputs (every
    # dataset key starting with `action` is typed ACTION), with no head for it.
    return train(
        rust_dataset,
        tmp_path_factory.mktemp("plain") / "act",
        "act",
        20,
        "--policy.chunk_size=30",
        "--policy.n_action_steps=30",
    )


@pytest.fixture(scope="session")
def trained_velocity_run(rust_dataset, tmp_path_factory) -> TrainRun:
    # A few hundred steps, so that the weights are far from their initial values.
    return train(
        rust_dataset, tmp_path_factory.mktemp("trained") / "act_velocity", "act_velocity", 200, "--policy.optimizer_lr=1e-3"
    )


def run_sim(checkpoint: Path, tmp_path: Path) -> tuple[subprocess.CompletedProcess, dict]:
    report = tmp_path / "report.json"
    cmd = [
        str(binary("TONAV_BIN", DEFAULT_BIN)),
        "sim",
        "--task",
        "drawer",
        "--policy",
        str(checkpoint),
        "--policy-latency-ms",
        "100",
        "--json",
        str(report),
    ]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=1800)
    # 0: the task was done, 1: it was not (an untrained policy); 2 is an error.
    assert proc.returncode in (0, 1), f"{' '.join(cmd)}\n{proc.stdout[-4000:]}\n{proc.stderr}"
    (r,) = json.loads(report.read_text())
    return proc, r


def check_rejections(proc: subprocess.CompletedProcess, report: dict) -> None:
    m = report["manipulation"]
    assert m is not None, "the mission did not reach the manipulation stage"
    assert m["chunks_submitted"] > 0
    assert sum(m["chunks_rejected_by_reason"].values()) == m["chunks_rejected"], m
    if m["chunks_rejected"]:
        first = m["first_rejection"]
        assert first["reason"] in m["chunks_rejected_by_reason"], m
        assert proc.stdout.count("chunk rejected (") == 1, proc.stdout
        assert "rejected chunks by reason" in proc.stdout and "first rejection" in proc.stdout
    else:
        assert m["first_rejection"] is None


def test_plain_lerobot_act_from_a_tonav_dataset_runs_in_tonav_sim(plain_act_run, tmp_path, capsys):
    ckpt = plain_act_run.checkpoint
    config = json.loads((ckpt / "config.json").read_text())
    assert config["type"] == "act" and "action.velocity" in config["output_features"]
    proc, report = run_sim(ckpt, tmp_path)
    assert "outputs without a head (ignored): action.velocity" in proc.stdout, proc.stdout[:2000]
    source = report["manipulation_source"]
    assert source["kind"] == "policy" and source["velocity_source"] == "finite_difference"
    check_rejections(proc, report)
    with capsys.disabled():
        m = report["manipulation"]
        print(
            f"\n[plain ACT, 20 steps] tonav sim: chunks {m['chunks_submitted']} submitted, "
            f"rejected {m['chunks_rejected_by_reason']}, task done: {report['manipulation_success']}"
        )


def test_trained_act_velocity_checkpoint_matches_pytorch_in_rust(trained_velocity_run, tmp_path, capsys):
    ckpt = trained_velocity_run.checkpoint
    reference = tmp_path / "reference.json"
    reference_chunk(ckpt, reference, seed=5)
    cmd = [str(binary("TONAV_ACT_BIN", DEFAULT_ACT_BIN)), str(ckpt), "--check", str(reference)]
    cmd += ["--tolerance", str(PARITY_TOLERANCE)]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    diffs = dict(re.findall(r"(positions|velocities): max \|rust - reference\| = ([0-9.e+-]+)", proc.stdout))
    assert set(diffs) == {"positions", "velocities"}, proc.stdout
    assert "velocities: Head" in proc.stdout
    with capsys.disabled():
        print(
            f"\n[act_velocity, 200 steps, trained in {trained_velocity_run.wall_s:.0f} s] Rust vs PyTorch "
            f"max abs: positions {diffs['positions']}, velocities {diffs['velocities']}"
        )


def test_act_velocity_checkpoint_runs_in_tonav_sim_with_its_head(trained_velocity_run, tmp_path):
    proc, report = run_sim(trained_velocity_run.checkpoint, tmp_path)
    assert "velocities from the velocity head" in proc.stdout, proc.stdout[:2000]
    source = report["manipulation_source"]
    assert source["kind"] == "policy" and source["velocity_source"] == "head"
    check_rejections(proc, report)


def run_eval(checkpoint: Path, tmp_path: Path, task: str, *extra: str) -> subprocess.CompletedProcess:
    cmd = [
        str(binary("TONAV_BIN", DEFAULT_BIN)),
        "eval",
        "--task",
        task,
        "--policy",
        str(checkpoint),
        "--policy-latency-ms",
        "100",
        *extra,
    ]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=1800)


def test_tonav_eval_runs_a_trained_checkpoint_over_seeds(trained_velocity_run, tmp_path, capsys):
    out = tmp_path / "eval.json"
    proc = run_eval(trained_velocity_run.checkpoint, tmp_path, "drawer", "--seeds", "2", "--json", str(out))
    assert proc.returncode == 0, proc.stdout[-4000:] + proc.stderr
    (report,) = json.loads(out.read_text())
    assert report["schema"] == "tonav-eval/1" and report["task"] == "drawer"
    assert report["start"] == "ready_pose" and not report["interrupted"]
    assert [r["seed"] for r in report["rows"]] == [1000000, 1000001]
    assert report["source"]["kind"] == "policy" and report["source"]["velocity_source"] == "head"
    assert report["source"]["latency"] == {"mode": "fixed", "latency_s": 0.1}
    s = report["summary"]
    assert s["runs"] == 2 and s["successes"] == sum(r["success"] for r in report["rows"])
    assert s["chunks_submitted"] == sum(r["chunks_submitted"] for r in report["rows"]) > 0
    assert "success " in proc.stdout and "seed" in proc.stdout
    with capsys.disabled():
        print(f"\n[act_velocity, 200 steps] tonav eval, 2 seeds: {s['successes']}/2, jerk {s['mean_rms_jerk_rad_s3']:.2f}")


def test_tonav_eval_refuses_a_checkpoint_of_another_task(trained_velocity_run, tmp_path):
    proc = run_eval(trained_velocity_run.checkpoint, tmp_path, "lamp", "--seeds", "1")
    assert proc.returncode == 2, proc.stdout[-2000:] + proc.stderr
    assert "trained on `drawer` demonstrations" in proc.stderr and "not on `lamp`" in proc.stderr, proc.stderr


def test_tonav_eval_refuses_a_directory_that_is_no_checkpoint(tmp_path):
    proc = run_eval(tmp_path, tmp_path, "drawer", "--seeds", "1")
    assert proc.returncode == 2, proc.stdout[-2000:] + proc.stderr
    assert "error: " in proc.stderr and str(tmp_path) in proc.stderr, proc.stderr


@pytest.fixture(scope="session")
def thumbnail_dataset(tmp_path_factory) -> Path:
    """``tonav teleop --randomize --thumbnail`` (2 drawer episodes), then its copy without images."""
    out = tmp_path_factory.mktemp("thumbnail")
    cmd = [str(binary("TONAV_BIN", DEFAULT_BIN)), "teleop", "--master", "sim", "--follower", "sim"]
    cmd += ["--task", "drawer", "--randomize", "--thumbnail", "--record", str(out), "--episodes", "2"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    info = json.loads((out / "drawer" / "meta" / "info.json").read_text())
    assert info["features"]["observation.environment_state"]["shape"] == [768], info["features"].keys()
    assert "observation.images.front" in info["features"]
    dst = out / "drawer-without-images"
    script = REPO / "python" / "lerobot_policy_act_velocity" / "scripts" / "without_images.py"
    proc = subprocess.run([sys.executable, str(script), str(out / "drawer"), str(dst)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    copied = json.loads((dst / "meta" / "info.json").read_text())
    assert "observation.images.front" not in copied["features"]
    assert copied["tonav_task"] == "drawer" and (dst / "meta" / "tonav_episodes.jsonl").is_file()
    return dst


@pytest.fixture(scope="session")
def thumbnail_run(thumbnail_dataset, tmp_path_factory) -> TrainRun:
    return train(
        thumbnail_dataset,
        tmp_path_factory.mktemp("thumbnail-train") / "act_velocity",
        "act_velocity",
        60,
        "--policy.optimizer_lr=1e-3",
        '--policy.normalization_mapping={"VISUAL": "IDENTITY", "STATE": "MEAN_STD", "ENV": "MEAN_STD", "ACTION": "MEAN_STD"}',
        env_extra={"TONAV_CACHE_FRAMES": "1"},
    )


def test_a_thumbnail_checkpoint_matches_pytorch_in_rust_and_runs_in_tonav_eval(thumbnail_run, tmp_path, capsys):
    ckpt = thumbnail_run.checkpoint
    config = json.loads((ckpt / "config.json").read_text())
    assert set(config["input_features"]) == {"observation.state", "observation.environment_state"}
    reference = tmp_path / "reference.json"
    ref = reference_chunk(ckpt, reference, seed=7)
    assert len(ref["env_state"]) == 768
    cmd = [str(binary("TONAV_ACT_BIN", DEFAULT_ACT_BIN)), str(ckpt), "--check", str(reference)]
    cmd += ["--tolerance", str(PARITY_TOLERANCE)]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    diffs = dict(re.findall(r"(positions|velocities): max \|rust - reference\| = ([0-9.e+-]+)", proc.stdout))
    assert set(diffs) == {"positions", "velocities"}, proc.stdout
    out = tmp_path / "eval.json"
    proc = run_eval(ckpt, tmp_path, "drawer", "--seeds", "1", "--json", str(out))
    assert proc.returncode == 0, proc.stdout[-4000:] + proc.stderr
    assert "observation.environment_state 768 (the RGB-D thumbnail)" in proc.stdout, proc.stdout[:2000]
    (report,) = json.loads(out.read_text())
    assert report["summary"]["chunks_submitted"] > 0
    # A thumbnail policy is still checked against its task.
    proc = run_eval(ckpt, tmp_path, "lamp", "--seeds", "1")
    assert proc.returncode == 2 and "not on `lamp`" in proc.stderr, proc.stderr
    with capsys.disabled():
        print(
            f"\n[act_velocity on the thumbnail, 60 steps, {thumbnail_run.wall_s:.0f} s] Rust vs PyTorch "
            f"max abs: positions {diffs['positions']}, velocities {diffs['velocities']}"
        )
