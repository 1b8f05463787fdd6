"""lerobot-train runs on the Rust-recorded dataset: the checkpoint contract the Rust loader
(tonav_policy::act) reads, save/load, the position-only baseline against plain ACT, and
the reference chunk script."""

from __future__ import annotations

import dataclasses
import importlib.util
import json
import statistics

import numpy as np
import pytest
import torch
from helpers import SCRIPTS, build_in_process, reference_chunk, tiny_config
from safetensors import safe_open
from safetensors.torch import load_file

from lerobot.policies.act.configuration_act import ACTConfig
from lerobot.policies.act.modeling_act import ACTPolicy
from lerobot_policy_act_velocity import ACTVelocityConfig, ACTVelocityPolicy

UNNORMALIZER = "policy_postprocessor_step_0_unnormalizer_processor.safetensors"
NORMALIZER = "policy_preprocessor_step_3_normalizer_processor.safetensors"
VELOCITY_KEYS = {"model.velocity_head.weight", "model.velocity_head.bias"}


def shapes(path) -> dict[str, tuple]:
    with safe_open(str(path), "pt") as f:
        return {k: tuple(f.get_slice(k).get_shape()) for k in f.keys()}


def act_twin(config: ACTVelocityConfig) -> ACTPolicy:
    """Plain LeRobot ACT with the same ACT fields and features."""
    kwargs = {f.name: getattr(config, f.name) for f in dataclasses.fields(ACTConfig) if f.init}
    return ACTPolicy(ACTConfig(**kwargs))


def load_checkpoint(path) -> ACTVelocityPolicy:
    from lerobot.configs.policies import PreTrainedConfig

    config = PreTrainedConfig.from_pretrained(path)
    config.pretrained_backbone_weights = None
    return ACTVelocityPolicy.from_pretrained(path, config=config)


def test_step_time(velocity_run, capsys):
    times = velocity_run.update_seconds()
    assert len(times) == 4
    with capsys.disabled():
        print(
            f"\n[act_velocity tiny config, batch 2] lerobot-train wall {velocity_run.wall_s:.1f} s for "
            f"{len(times)} steps; update per step: median {statistics.median(times):.3f} s "
            f"(first {times[0]:.3f} s)"
        )


def test_velocity_checkpoint(velocity_run, rust_dataset):
    ckpt = velocity_run.checkpoint
    config = json.loads((ckpt / "config.json").read_text())
    assert config["type"] == "act_velocity" and config["use_velocity_head"] is True
    assert config["chunk_size"] == config["n_action_steps"] == 30
    assert config["pretrained_backbone_weights"] is None and config["kl_weight"] == 10.0
    a = config["output_features"]["action"]["shape"][0]
    assert config["output_features"]["action.velocity"] == {"type": "ACTION", "shape": [a]}
    # Exactly ACT's tensors plus the velocity head.
    saved = shapes(ckpt / "model.safetensors")
    policy = load_checkpoint(ckpt)
    act = act_twin(policy.config)
    assert set(saved) == set(act.state_dict()) | VELOCITY_KEYS
    assert saved["model.velocity_head.weight"] == (a, config["dim_model"])
    assert saved["model.velocity_head.bias"] == (a,)
    assert saved["model.action_head.weight"] == (a, config["dim_model"])
    # The velocity stats, where the Rust loader reads them: the dataset's recorded ones.
    stats = load_file(str(ckpt / UNNORMALIZER))
    recorded = json.loads((rust_dataset / "meta" / "stats.json").read_text())["action.velocity"]
    for name in ("mean", "std", "min", "max"):
        key = f"action.velocity.{name}"
        assert stats[key].shape == (a,), key
        np.testing.assert_allclose(stats[key].numpy(), np.asarray(recorded[name], np.float32), rtol=1e-6)
    assert "action.velocity.mean" in load_file(str(ckpt / NORMALIZER))
    # The terms were logged and finite.
    for name in ("l1_loss", "kld_loss", "velocity_loss", "consistency_loss"):
        values = velocity_run.logged(name)
        assert len(values) == 4 and all(np.isfinite(values)), name


def test_position_only_checkpoint(position_run):
    ckpt = position_run.checkpoint
    config = json.loads((ckpt / "config.json").read_text())
    assert config["type"] == "act_velocity" and config["use_velocity_head"] is False
    saved = shapes(ckpt / "model.safetensors")
    policy = load_checkpoint(ckpt)
    act = act_twin(policy.config)
    assert saved == {k: tuple(v.shape) for k, v in act.state_dict().items()}
    assert not any("velocity" in k for k in saved)
    assert position_run.logged("velocity_loss") == [] and len(position_run.logged("l1_loss")) == 4


def _act_loaded_from(policy: ACTVelocityPolicy, ckpt) -> ACTPolicy:
    act = act_twin(policy.config)
    state = {k: v for k, v in load_file(str(ckpt / "model.safetensors")).items() if k not in VELOCITY_KEYS}
    act.load_state_dict(state, strict=True)
    return act


def _losses(policy, batch, seed=7):
    policy.train()
    torch.manual_seed(seed)
    return policy.forward(batch)


def test_position_only_loss_equals_act(position_run, rust_dataset):
    ckpt = position_run.checkpoint
    policy = load_checkpoint(ckpt)
    act = _act_loaded_from(policy, ckpt)
    _, _, _, batch, _ = build_in_process(rust_dataset, tiny_config(use_velocity_head=False))
    loss, log = _losses(policy, batch)
    act_loss, act_log = _losses(act, batch)
    assert torch.equal(loss, act_loss) and log == act_log


def test_velocity_head_leaves_act_terms_unchanged(velocity_run, rust_dataset):
    ckpt = velocity_run.checkpoint
    _, _, _, batch, dataset = build_in_process(rust_dataset)
    policy = load_checkpoint(ckpt)
    # The stats the training run had (from_pretrained is not given any).
    from lerobot_policy_act_velocity.modeling_act_velocity import make_action_normalizer

    policy._action_normalizer = make_action_normalizer(dataset.meta.stats, policy.config.normalization_mapping)
    act = _act_loaded_from(policy, ckpt)
    loss, log = _losses(policy, batch)
    _, act_log = _losses(act, batch)
    assert log["l1_loss"] == act_log["l1_loss"] and log["kld_loss"] == act_log["kld_loss"]
    expected = (
        log["l1_loss"]
        + 0.1 * log["velocity_loss"]
        + 0.1 * log["consistency_loss"]
        + 10.0 * log["kld_loss"]
    )
    assert loss.item() == pytest.approx(expected, rel=1e-5)


def test_save_load_round_trip(rust_dataset, tmp_path):
    policy, pre, post, batch, _ = build_in_process(rust_dataset)
    optimizer = torch.optim.AdamW(policy.get_optim_params(), lr=1e-3)
    loss, _ = policy.forward(batch)
    loss.backward()
    optimizer.step()  # away from the initial weights
    positions, velocities = policy.predict_action_velocity_chunk(batch)
    policy.save_pretrained(tmp_path)
    pre.save_pretrained(tmp_path)
    post.save_pretrained(tmp_path)
    assert VELOCITY_KEYS <= set(shapes(tmp_path / "model.safetensors"))
    loaded = load_checkpoint(tmp_path)
    positions2, velocities2 = loaded.predict_action_velocity_chunk(batch)
    assert torch.equal(positions, positions2) and torch.equal(velocities, velocities2)
    assert torch.equal(loaded.predict_action_chunk(batch), positions)


def test_reference_chunk(velocity_run, tmp_path):
    ckpt = velocity_run.checkpoint
    ref = reference_chunk(ckpt, tmp_path / "reference.json", seed=3)
    config = json.loads((ckpt / "config.json").read_text())
    state_dim = config["input_features"]["observation.state"]["shape"][0]
    a, chunk = config["output_features"]["action"]["shape"][0], config["chunk_size"]
    assert len(ref["state"]) == state_dim and all(-1 <= x <= 1 for x in ref["state"])
    cams = {k: v["shape"] for k, v in config["input_features"].items() if v["type"] == "VISUAL"}
    assert set(ref["images"]) == set(cams)
    for key, shape in cams.items():
        assert len(ref["images"][key]) == int(np.prod(shape))
        assert all(0 <= x <= 1 for x in ref["images"][key])
    assert ref["velocity_source"] == "head"
    positions, velocities = np.asarray(ref["positions"]), np.asarray(ref["velocities"])
    assert positions.shape == velocities.shape == (chunk, a)
    # Recompute in-process from the file's inputs, velocities by the Rust loader's formula
    # (norm * std + mean with the unnormalizer's action.velocity stats).
    from lerobot.policies.factory import make_pre_post_processors

    policy = load_checkpoint(ckpt)
    pre, post = make_pre_post_processors(policy.config, pretrained_path=str(ckpt))
    obs = {"observation.state": torch.tensor(ref["state"], dtype=torch.float32)}
    for key, shape in cams.items():
        obs[key] = torch.tensor(ref["images"][key], dtype=torch.float32).reshape(shape)
    pos_norm, vel_norm = policy.predict_action_velocity_chunk(pre(obs))
    stats = load_file(str(ckpt / UNNORMALIZER))
    vel = vel_norm[0] * stats["action.velocity.std"] + stats["action.velocity.mean"]
    pos = pos_norm[0] * stats["action.std"] + stats["action.mean"]
    np.testing.assert_allclose(velocities, vel.numpy(), rtol=0, atol=1e-6)
    np.testing.assert_allclose(positions, pos.numpy(), rtol=0, atol=1e-6)
    np.testing.assert_allclose(positions, post(pos_norm)[0].numpy(), rtol=0, atol=0)


def test_reference_chunk_without_head(position_run, tmp_path):
    spec = importlib.util.spec_from_file_location("reference_chunk", SCRIPTS / "reference_chunk.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    ref = module.reference(position_run.checkpoint, seed=1)
    assert ref["velocities"] is None and ref["velocity_source"] == "finite_difference"
    assert len(ref["positions"]) == 30
    assert module.reference(position_run.checkpoint, seed=1) == ref  # deterministic


def test_head_and_config_must_agree(position_run, tmp_path):
    import shutil

    ckpt = shutil.copytree(position_run.checkpoint, tmp_path / "ckpt")
    config = json.loads((ckpt / "config.json").read_text())
    config["use_velocity_head"] = True
    (ckpt / "config.json").write_text(json.dumps(config))
    with pytest.raises(ValueError, match=r"velocity head tensors none do not match .*use_velocity_head=True"):
        load_checkpoint(ckpt)


def test_the_frame_cache_keeps_camera_free_frames_only_when_asked(rust_dataset, tmp_path, monkeypatch):
    """TONAV_CACHE_FRAMES=1: a camera-free dataset's frames come back equal (and from the
    cache) on the second read; a dataset with a camera is never cached."""
    from helpers import copy_dataset, drop_feature
    from lerobot.datasets import LeRobotDataset
    from lerobot.datasets import factory

    from lerobot_policy_act_velocity import patches

    no_camera = copy_dataset(rust_dataset, tmp_path / "no-camera")
    drop_feature(no_camera, "observation.images.front")

    def dataset(root):
        cfg = tiny_config()
        from lerobot.datasets import LeRobotDatasetMetadata

        meta = LeRobotDatasetMetadata(f"local/{root.name}", root=root)
        delta = factory.resolve_delta_timestamps(cfg, meta)
        return LeRobotDataset(f"local/{root.name}", root=root, delta_timestamps=delta)

    monkeypatch.setenv(patches.CACHE_ENV, "1")
    ds = dataset(no_camera)
    assert patches.frame_cache_enabled(ds)
    first = ds[5]
    again = ds[5]
    assert again is not first and set(again) == set(first)
    for key, value in first.items():
        if isinstance(value, torch.Tensor):
            assert torch.equal(value, again[key]), key
    assert again["action"] is first["action"], "the second read did not come from the cache"
    assert list(ds.__dict__[patches._CACHE_ATTR]) == [5]
    # With a camera: LeRobot's frame each time.
    with_camera = dataset(rust_dataset)
    assert not patches.frame_cache_enabled(with_camera)
    assert with_camera[5]["action"] is not with_camera[5]["action"]
    # Not asked: nothing kept.
    monkeypatch.delenv(patches.CACHE_ENV)
    plain = dataset(no_camera)
    assert plain[5]["action"] is not plain[5]["action"]
    assert patches._CACHE_ATTR not in plain.__dict__
