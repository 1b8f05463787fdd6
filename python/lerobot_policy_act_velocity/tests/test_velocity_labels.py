"""Velocity labels: the recorded action.velocity, else forward differences of action."""

from __future__ import annotations

import logging

import numpy as np
import pytest
import torch
from helpers import build_in_process, copy_dataset, drop_feature

from lerobot_policy_act_velocity.modeling_act_velocity import transform
from lerobot_policy_act_velocity.velocity import (
    chunk_velocity_labels,
    frame_velocity_labels,
    velocity_stats,
)


def test_frame_rule():
    a = np.array([[0.0], [0.1], [0.3], [0.6]])
    np.testing.assert_allclose(frame_velocity_labels(a, 10.0)[:, 0], [1.0, 2.0, 3.0, 3.0])
    np.testing.assert_array_equal(frame_velocity_labels(np.array([[0.5, 1.0]]), 30.0), [[0.0, 0.0]])
    np.testing.assert_allclose(frame_velocity_labels(np.array([[0.0], [0.2]]), 5.0)[:, 0], [1.0, 1.0])
    # tonav-policy/src/losses.rs, `velocity_labels` doc test (dt 0.1 s).
    np.testing.assert_allclose(frame_velocity_labels(np.array([[0.0], [0.1], [0.3]]), 10.0)[:, 0], [1.0, 2.0, 2.0])


def test_chunk_rule_matches_frame_rule():
    rng = np.random.default_rng(0)
    episode = np.cumsum(rng.normal(0, 0.01, (12, 3)), axis=0)
    fps = 30.0
    per_frame = frame_velocity_labels(episode, fps)
    # A chunk inside the episode: equal except at the chunk's last step, which repeats
    # the previous difference.
    chunk = torch.from_numpy(episode[2:7][None])
    labels = chunk_velocity_labels(chunk, None, fps)[0].numpy()
    np.testing.assert_allclose(labels[:-1], per_frame[2:6], rtol=0, atol=1e-12)
    np.testing.assert_allclose(labels[-1], labels[-2], rtol=0, atol=0)
    # A chunk running past the episode end (LeRobot repeats the last frame and pads):
    # equal on every valid step, the episode's last frame included.
    idx = np.minimum(np.arange(8, 8 + 6), 11)
    chunk = torch.from_numpy(episode[idx][None])
    is_pad = torch.from_numpy((np.arange(8, 8 + 6) > 11)[None])
    labels = chunk_velocity_labels(chunk, is_pad, fps)[0].numpy()
    np.testing.assert_allclose(labels[:4], per_frame[8:12], rtol=0, atol=1e-12)
    # One step: zeros.
    assert torch.equal(chunk_velocity_labels(chunk[:, :1], None, fps), torch.zeros_like(chunk[:, :1]))


def test_recorded_velocity_is_the_label(rust_dataset):
    policy, _, _, batch, dataset = build_in_process(rust_dataset)
    assert policy.dataset_report.recorded_velocity
    chunk = policy.config.chunk_size
    assert batch["action.velocity"].shape == batch["action"].shape == (3, chunk, policy.config.action_feature.shape[0])
    assert torch.equal(batch["action.velocity_is_pad"], batch["action_is_pad"])
    # The batch carries the raw recorded values: the frames' own action.velocity.
    first = dataset[0]
    assert torch.equal(batch["action.velocity"][0], first["action.velocity"])
    stats = dataset.meta.stats["action.velocity"]
    expected = (batch["action.velocity"] - torch.as_tensor(stats["mean"], dtype=torch.float32)) / (
        torch.as_tensor(stats["std"], dtype=torch.float32) + 1e-8
    )
    torch.testing.assert_close(policy.velocity_labels(batch), expected, rtol=0, atol=1e-6)


def test_finite_difference_fallback(rust_dataset, tmp_path, caplog):
    root = copy_dataset(rust_dataset, tmp_path / "no_velocity")
    drop_feature(root, "action.velocity")
    with caplog.at_level(logging.WARNING):
        policy, pre, post, batch, dataset = build_in_process(root)
    assert "no 'action.velocity' feature" in caplog.text and "forward differences" in caplog.text
    assert not policy.dataset_report.recorded_velocity
    assert "action.velocity" not in batch
    # Stats of the per-frame rule over every episode, saved like recorded ones.
    fps = dataset.meta.fps
    actions = np.asarray(dataset.hf_dataset["action"], dtype=np.float64)
    episodes = np.asarray(dataset.hf_dataset["episode_index"])
    labels = np.concatenate([frame_velocity_labels(actions[episodes == e], fps) for e in np.unique(episodes)])
    stats = dataset.meta.stats["action.velocity"]
    for name, value in velocity_stats(labels).items():
        np.testing.assert_allclose(stats[name], value, rtol=1e-9, atol=1e-9, err_msg=name)
    assert "action.velocity" in policy.config.output_features
    assert "action.velocity.mean" in post.steps[0].state_dict()
    # The label: the chunk rule on the unnormalised action chunk, then normalised.
    q = transform(policy._action_normalizer, batch["action"], "action", inverse=True)
    raw = chunk_velocity_labels(q, batch["action_is_pad"], fps)
    expected = transform(policy._action_normalizer, raw, "action.velocity", inverse=False)
    torch.testing.assert_close(policy.velocity_labels(batch), expected)
    # And it trains.
    loss, log = policy.forward(batch)
    loss.backward()
    assert np.isfinite(loss.item()) and set(log) >= {"l1_loss", "kld_loss", "velocity_loss", "consistency_loss"}


@pytest.mark.parametrize("episode_frames", [1, 2, 5])
def test_short_episodes(episode_frames):
    a = np.linspace(0, 1, episode_frames * 2).reshape(episode_frames, 2)
    v = frame_velocity_labels(a, 30.0)
    assert v.shape == a.shape and np.isfinite(v).all()
