"""The changes this plugin makes to LeRobot at import time.

1. LeRobot 0.6.1's ``lerobot.datasets.factory.resolve_delta_timestamps`` gives frame offsets
to the exact key ``action`` only, so a dataset's ``action.velocity`` would arrive as a
single frame instead of a chunk. :func:`install` wraps it: when the config is an
``act_velocity`` config with ``use_velocity_head`` and the dataset has ``action.velocity``,
that key gets the same offsets as ``action`` (LeRobot then also returns
``action.velocity_is_pad``). For every other policy type the original result is returned
unchanged. ``make_dataset`` / ``make_train_eval_datasets`` look the function up in their
module at call time, which is why wrapping the module attribute is enough.

2. Opt-in (``TONAV_CACHE_FRAMES=1`` in the environment), for datasets without cameras only:
``LeRobotDataset.__getitem__`` keeps each frame it built, so that every epoch after the
first reads memory. LeRobot builds a training sample in ~20 ms on a 2-core CPU (the 30-step
action and velocity windows, converted row by row), 0.6 s a batch of 32, against ~0.03 s
for the training step of an ACT on ``tonav teleop --thumbnail``'s environment state; a
camera-free dataset's sample is the same on every call (no decoding, no random image
transforms), so keeping it changes nothing but the time. Datasets with a camera and all
other cases call LeRobot unchanged. Each entry is a shallow copy of LeRobot's dict (its
tensors are shared; the training code reads them).
"""

from __future__ import annotations

import functools
import os

from .features import ACTION, ACTION_VELOCITY

_MARK = "_act_velocity_wrapped"
CACHE_ENV = "TONAV_CACHE_FRAMES"
_CACHE_ATTR = "_tonav_frame_cache"


def install() -> None:
    """Installs both patches once (idempotent)."""
    _install_delta_timestamps()
    _install_frame_cache()


def frame_cache_enabled(dataset) -> bool:
    """Whether ``dataset``'s frames are kept: asked for, and the dataset has no camera."""
    return os.environ.get(CACHE_ENV) == "1" and not dataset.meta.camera_keys


def _install_frame_cache() -> None:
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    original = LeRobotDataset.__getitem__
    if getattr(original, _MARK, False):
        return

    @functools.wraps(original)
    def __getitem__(self, idx):
        if isinstance(idx, slice) or not frame_cache_enabled(self):
            return original(self, idx)
        cache = self.__dict__.setdefault(_CACHE_ATTR, {})
        key = int(idx)
        item = cache.get(key)
        if item is None:
            item = original(self, idx)
            cache[key] = item
        return dict(item)

    setattr(__getitem__, _MARK, True)
    LeRobotDataset.__getitem__ = __getitem__


def _install_delta_timestamps() -> None:
    from lerobot.datasets import factory

    original = factory.resolve_delta_timestamps
    if getattr(original, _MARK, False):
        return

    @functools.wraps(original)
    def resolve_delta_timestamps(cfg, ds_meta):
        result = original(cfg, ds_meta)
        from .configuration_act_velocity import ACTVelocityConfig

        if (
            isinstance(cfg, ACTVelocityConfig)
            and cfg.use_velocity_head
            and result is not None
            and ACTION in result
            and ACTION_VELOCITY in ds_meta.features
        ):
            result = dict(result)
            result[ACTION_VELOCITY] = list(result[ACTION])
        return result

    setattr(resolve_delta_timestamps, _MARK, True)
    factory.resolve_delta_timestamps = resolve_delta_timestamps
