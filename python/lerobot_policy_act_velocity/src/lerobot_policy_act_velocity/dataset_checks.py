"""Checks of a training dataset, run when the policy is built from dataset metadata
(``make_policy`` passes ``dataset_meta``), i.e. before the first training step.

Every failure is a :class:`DatasetValidationError` (a ``ValueError``) whose message names
the feature, and for bad values the episode and frame.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from .features import ACTION, ACTION_VELOCITY, ENVIRONMENT_STATE, IMAGE_PREFIX, STATE
from .velocity import frame_velocity_labels, velocity_stats

logger = logging.getLogger(__name__)


class DatasetValidationError(ValueError):
    """The dataset cannot train an ``act_velocity`` policy."""


class MissingFeatureError(DatasetValidationError):
    """A feature the policy needs is not in the dataset."""


class FeatureShapeError(DatasetValidationError):
    """A feature's size differs from what another feature or the config implies."""


class NonFiniteValueError(DatasetValidationError):
    """A recorded frame holds NaN or infinity."""


@dataclass
class DatasetReport:
    """What the checks found."""

    fps: float
    state_dim: int
    action_dim: int
    cameras: list[str]
    recorded_velocity: bool
    frames: int = 0
    # Stats of the finite-difference velocity labels (only without a recorded velocity).
    fallback_velocity_stats: dict[str, np.ndarray] | None = None
    notes: list[str] = field(default_factory=list)


def _camera_keys(features: dict[str, Any]) -> list[str]:
    return [
        k
        for k, ft in features.items()
        if k.startswith(IMAGE_PREFIX) and ft.get("dtype") in ("image", "video")
    ]


def _vector_dim(features: dict[str, Any], key: str) -> int:
    shape = tuple(features[key].get("shape") or ())
    if len(shape) != 1 or shape[0] < 1:
        raise FeatureShapeError(f"feature '{key}' must be a 1-D vector, the dataset gives shape {list(shape)}")
    return int(shape[0])


def check_features(features: dict[str, Any], config: Any | None = None) -> tuple[int, int, list[str], bool]:
    """Presence and sizes. Returns (state_dim, action_dim, cameras, has action.velocity)."""
    cameras = _camera_keys(features)
    missing = [k for k in (STATE, ACTION) if k not in features]
    if not cameras and ENVIRONMENT_STATE not in features:
        # ACT needs an image or an environment state (tonav's: the RGB-D thumbnail).
        missing.insert(
            1 if STATE in missing else 0,
            f"a camera (observation.images.<name>) or '{ENVIRONMENT_STATE}'",
        )
    if missing:
        raise MissingFeatureError(
            "the dataset lacks the feature(s) the act_velocity policy needs: "
            + ", ".join(f"'{m}'" for m in missing)
            + f" (it has: {', '.join(sorted(features))})"
        )
    state_dim = _vector_dim(features, STATE)
    action_dim = _vector_dim(features, ACTION)
    if state_dim != action_dim:
        raise FeatureShapeError(
            f"'{STATE}' has {state_dim} values but '{ACTION}' has {action_dim}: the policy predicts "
            "joint targets for the joints it observes, so both must have the same size"
        )
    recorded_velocity = ACTION_VELOCITY in features
    if recorded_velocity:
        vel_dim = _vector_dim(features, ACTION_VELOCITY)
        if vel_dim != action_dim:
            raise FeatureShapeError(
                f"'{ACTION_VELOCITY}' has {vel_dim} values but '{ACTION}' has {action_dim}: "
                "one velocity per action value is needed"
            )
    sizes = {}
    for cam in cameras:
        shape = tuple(features[cam].get("shape") or ())
        names = features[cam].get("names") or []
        if len(shape) != 3:
            raise FeatureShapeError(f"camera '{cam}' must be an image (height, width, 3), got shape {list(shape)}")
        # LeRobot stores (height, width, channels); accept (channels, height, width) by name.
        if list(names)[:1] == ["channels"]:
            c, h, w = shape
        else:
            h, w, c = shape
        if c != 3:
            raise FeatureShapeError(f"camera '{cam}' has {c} channels, 3 (RGB) are needed")
        sizes[cam] = (h, w)
    if len(set(sizes.values())) > 1:
        raise FeatureShapeError(
            "all cameras must have the same size (ACT and the Rust loader need it): "
            + ", ".join(f"'{k}' {h}x{w}" for k, (h, w) in sizes.items())
        )
    if config is not None:
        _check_against_config(config, state_dim, action_dim, sizes)
    return state_dim, action_dim, cameras, recorded_velocity


def _check_against_config(config: Any, state_dim: int, action_dim: int, sizes: dict[str, tuple]) -> None:
    inputs = dict(getattr(config, "input_features", None) or {})
    outputs = dict(getattr(config, "output_features", None) or {})
    st = inputs.get(STATE)
    if st is not None and tuple(st.shape) != (state_dim,):
        raise FeatureShapeError(
            f"the config's input feature '{STATE}' has shape {list(st.shape)} but the dataset's has [{state_dim}]"
        )
    for key in (ACTION, ACTION_VELOCITY):
        ft = outputs.get(key)
        if ft is not None and tuple(ft.shape) != (action_dim,):
            raise FeatureShapeError(
                f"the config's output feature '{key}' has shape {list(ft.shape)} but the dataset's "
                f"'{ACTION}' has [{action_dim}]"
            )
    for key, ft in inputs.items():
        if not key.startswith(IMAGE_PREFIX):
            continue
        if key not in sizes:
            raise MissingFeatureError(f"the config's camera '{key}' is not in the dataset (it has: {', '.join(sizes)})")
        h, w = sizes[key]
        if tuple(ft.shape)[-2:] != (h, w):
            raise FeatureShapeError(
                f"the config's camera '{key}' has shape {list(ft.shape)} but the dataset's is {h}x{w}"
            )


def _vectors(table: pa.Table, key: str, file: Path) -> np.ndarray:
    if key not in table.column_names:
        raise MissingFeatureError(f"feature '{key}' is in meta/info.json but not in {file}")
    col = table.column(key).combine_chunks()
    n = len(col)
    if pa.types.is_fixed_size_list(col.type) or pa.types.is_list(col.type) or pa.types.is_large_list(col.type):
        flat = pc.list_flatten(col).to_numpy(zero_copy_only=False).astype(np.float64)
    else:
        flat = col.to_numpy(zero_copy_only=False).astype(np.float64)
    if n and flat.size % n:
        raise FeatureShapeError(f"feature '{key}' in {file} does not split into {n} rows")
    return flat.reshape(n, -1) if n else flat.reshape(0, 1)


def scan_frames(root: Path, keys: list[str], *, keep: tuple[str, ...] = ()) -> dict[str, Any]:
    """Reads ``keys`` from every ``data/**/*.parquet`` under ``root``; raises
    :class:`NonFiniteValueError` naming the feature, episode and frame of the first NaN/inf.
    Returns ``{"frames": n, "episodes": {ep: {key: (frames, dim) array sorted by frame}}}`` for
    the keys in ``keep``."""
    files = sorted((Path(root) / "data").glob("**/*.parquet"))
    if not files:
        raise MissingFeatureError(f"no data/**/*.parquet files under {root}")
    kept: dict[int, dict[str, list]] = {}
    frames = 0
    for file in files:
        table = pq.read_table(file, columns=[*keys, "episode_index", "frame_index"])
        episodes = table.column("episode_index").to_numpy()
        frame_idx = table.column("frame_index").to_numpy()
        frames += table.num_rows
        for key in keys:
            values = _vectors(table, key, file)
            bad_rows = np.flatnonzero(~np.isfinite(values).all(axis=1))
            if bad_rows.size:
                r = int(bad_rows[0])
                j = int(np.flatnonzero(~np.isfinite(values[r]))[0])
                raise NonFiniteValueError(
                    f"feature '{key}' holds a non-finite value ({values[r, j]}) at episode "
                    f"{int(episodes[r])}, frame {int(frame_idx[r])} (element {j}; {bad_rows.size} frame(s) "
                    f"affected in {file.relative_to(root)})"
                )
            if key in keep:
                for ep in np.unique(episodes):
                    rows = np.flatnonzero(episodes == ep)
                    slot = kept.setdefault(int(ep), {}).setdefault(key, [])
                    slot.append((frame_idx[rows], values[rows]))
    out: dict[int, dict[str, np.ndarray]] = {}
    for ep, by_key in kept.items():
        out[ep] = {}
        for key, parts in by_key.items():
            idx = np.concatenate([p[0] for p in parts])
            vals = np.concatenate([p[1] for p in parts])
            out[ep][key] = vals[np.argsort(idx, kind="stable")]
    return {"frames": frames, "episodes": out}


def check_dataset(dataset_meta: Any, config: Any | None = None) -> DatasetReport:
    """All checks on a ``LeRobotDatasetMetadata`` (features, sizes, config, finite values).

    Without a recorded ``action.velocity`` it logs that finite differences of ``action`` are
    used and returns their stats (per-frame rule of :mod:`.velocity`)."""
    features = dict(dataset_meta.features)
    state_dim, action_dim, cameras, recorded = check_features(features, config)
    fps = float(dataset_meta.fps)
    keys = [STATE, ACTION] + ([ACTION_VELOCITY] if recorded else [])
    scan = scan_frames(Path(dataset_meta.root), keys, keep=() if recorded else (ACTION,))
    report = DatasetReport(
        fps=fps,
        state_dim=state_dim,
        action_dim=action_dim,
        cameras=cameras,
        recorded_velocity=recorded,
        frames=scan["frames"],
    )
    if not recorded:
        labels = [frame_velocity_labels(ep[ACTION], fps) for ep in scan["episodes"].values()]
        report.fallback_velocity_stats = velocity_stats(np.concatenate(labels))
        note = (
            f"the dataset has no '{ACTION_VELOCITY}' feature: velocity labels are forward differences of "
            f"'{ACTION}' at {fps:g} fps (the last step of a chunk repeats the previous difference)"
        )
        report.notes.append(note)
        logger.warning(note)
    return report
