"""Test helpers: edited copies of a LeRobot v3 dataset, and lerobot-train runs."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

REPO = Path(__file__).resolve().parents[3]
PACKAGE = Path(__file__).resolve().parents[1]
SCRIPTS = PACKAGE / "scripts"

# Keeps every lerobot-train run of the tests small: the brief's tiny transformer.
TINY_POLICY = [
    "--policy.dim_model=32",
    "--policy.n_heads=2",
    "--policy.dim_feedforward=64",
    "--policy.n_encoder_layers=1",
    "--policy.latent_dim=8",
    "--policy.n_vae_encoder_layers=1",
]


def copy_dataset(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst)
    return dst


def _data_files(root: Path) -> list[Path]:
    return sorted((root / "data").glob("**/*.parquet"))


def _edit_json(path: Path, edit) -> None:
    data = json.loads(path.read_text())
    edit(data)
    path.write_text(json.dumps(data, indent=4))


def drop_feature(root: Path, key: str) -> None:
    """Removes feature ``key`` from info.json, stats.json and the data files."""
    _edit_json(root / "meta" / "info.json", lambda d: d["features"].pop(key))
    stats = root / "meta" / "stats.json"
    if stats.exists():
        _edit_json(stats, lambda d: d.pop(key, None))
    for file in _data_files(root):
        table = pq.read_table(file)
        meta = dict(table.schema.metadata or {})
        if b"huggingface" in meta:
            hf = json.loads(meta[b"huggingface"])
            hf.get("info", {}).get("features", {}).pop(key, None)
            meta[b"huggingface"] = json.dumps(hf).encode()
        table = table.drop_columns([key]).replace_schema_metadata(meta)
        pq.write_table(table, file)


def set_info_shape(root: Path, key: str, shape: list[int]) -> None:
    """Changes the declared shape of ``key`` in meta/info.json only."""
    _edit_json(root / "meta" / "info.json", lambda d: d["features"][key].__setitem__("shape", shape))


def set_value(root: Path, key: str, episode: int, frame: int, element: int, value: float) -> None:
    """Writes ``value`` into element ``element`` of feature ``key`` at (episode, frame)."""
    for file in _data_files(root):
        table = pq.read_table(file)
        eps = table.column("episode_index").to_numpy()
        frames = table.column("frame_index").to_numpy()
        rows = np.flatnonzero((eps == episode) & (frames == frame))
        if not rows.size:
            continue
        col_index = table.column_names.index(key)
        col = table.column(key).combine_chunks()
        values = [list(v) for v in col.to_pylist()]  # list<float> (Rust) or fixed_size_list (LeRobot)
        values[rows[0]][element] = value
        new = pa.array(values, type=col.type)
        table = table.set_column(col_index, table.schema.field(col_index), new)
        pq.write_table(table, file)
        return
    raise AssertionError(f"no frame {frame} of episode {episode} in {root}")


def lerobot_train_command() -> list[str]:
    script = Path(sys.executable).parent / "lerobot-train"
    if script.exists():
        return [str(script)]
    return [sys.executable, "-m", "lerobot.scripts.lerobot_train"]


@dataclass
class TrainRun:
    output_dir: Path
    returncode: int
    log: str
    wall_s: float

    @property
    def checkpoint(self) -> Path:
        return self.output_dir / "checkpoints" / "last" / "pretrained_model"

    def update_seconds(self) -> list[float]:
        """``updt_s`` of every logged step (forward + backward + optimizer)."""
        return [float(x) for x in re.findall(r"updt_s:([0-9.]+)", self.log)]

    def logged(self, name: str) -> list[float]:
        return [float(x) for x in re.findall(rf"\b{name}:([-0-9.eE+naninf]+)", self.log)]


def run_train(dataset: Path, output_dir: Path, *extra: str, steps: int = 4, batch_size: int = 2) -> TrainRun:
    """``lerobot-train`` on a local dataset, CPU, offline, the tiny config."""
    cmd = [
        *lerobot_train_command(),
        "--policy.type=act_velocity",
        f"--dataset.repo_id=local/{dataset.name}",
        f"--dataset.root={dataset}",
        "--policy.device=cpu",
        "--policy.push_to_hub=false",
        "--wandb.enable=false",
        "--num_workers=0",
        f"--batch_size={batch_size}",
        f"--steps={steps}",
        f"--save_freq={steps}",
        "--log_freq=1",
        f"--output_dir={output_dir}",
        *TINY_POLICY,
        *extra,
    ]
    env = dict(os.environ, HF_HUB_OFFLINE="1", HF_DATASETS_OFFLINE="1", TOKENIZERS_PARALLELISM="false")
    start = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=900)
    return TrainRun(output_dir, proc.returncode, proc.stdout + proc.stderr, time.perf_counter() - start)


TINY_FIELDS = dict(
    dim_model=32,
    n_heads=2,
    dim_feedforward=64,
    n_encoder_layers=1,
    latent_dim=8,
    n_vae_encoder_layers=1,
)


def tiny_config(**overrides):
    from lerobot_policy_act_velocity import ACTVelocityConfig

    return ACTVelocityConfig(device="cpu", push_to_hub=False, **{**TINY_FIELDS, **overrides})


def build_in_process(root: Path, config=None, *, batch_size: int = 3, seed: int = 0):
    """What lerobot-train does before its first step, in-process: the dataset (with the
    plugin's delta timestamps), ``make_policy``, the processors and one preprocessed batch.
    Returns (policy, preprocessor, postprocessor, batch, dataset)."""
    import torch
    from lerobot.datasets import LeRobotDataset, LeRobotDatasetMetadata
    from lerobot.datasets import factory
    from lerobot.policies.factory import make_policy, make_pre_post_processors
    from lerobot.utils.collate import lerobot_collate_fn

    config = config or tiny_config()
    meta = LeRobotDatasetMetadata(f"local/{root.name}", root=root)
    delta = factory.resolve_delta_timestamps(config, meta)
    dataset = LeRobotDataset(f"local/{root.name}", root=root, delta_timestamps=delta)
    torch.manual_seed(seed)
    policy = make_policy(config, ds_meta=dataset.meta)
    pre, post = make_pre_post_processors(config, dataset_stats=dataset.meta.stats)
    # Frames near an episode end too, so padding shows up.
    n = len(dataset)
    picks = [0, n // 2, n - 2][:batch_size]
    batch = pre(lerobot_collate_fn([dataset[i] for i in picks]))
    return policy, pre, post, batch, dataset


def reference_chunk(checkpoint: Path, out: Path, seed: int) -> dict:
    """Runs ``scripts/reference_chunk.py`` on ``checkpoint`` and returns the JSON it wrote."""
    proc = subprocess.run(
        [sys.executable, str(SCRIPTS / "reference_chunk.py"), str(checkpoint), str(out), "--seed", str(seed)],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return json.loads(out.read_text())
