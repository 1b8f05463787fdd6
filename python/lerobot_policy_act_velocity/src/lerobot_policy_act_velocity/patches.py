"""The one change this plugin makes to LeRobot at import time.

LeRobot 0.6.1's ``lerobot.datasets.factory.resolve_delta_timestamps`` gives frame offsets
to the exact key ``action`` only, so a dataset's ``action.velocity`` would arrive as a
single frame instead of a chunk. :func:`install` wraps it: when the config is an
``act_velocity`` config with ``use_velocity_head`` and the dataset has ``action.velocity``,
that key gets the same offsets as ``action`` (LeRobot then also returns
``action.velocity_is_pad``). For every other policy type the original result is returned
unchanged. ``make_dataset`` / ``make_train_eval_datasets`` look the function up in their
module at call time, which is why wrapping the module attribute is enough.
"""

from __future__ import annotations

import functools

from .features import ACTION, ACTION_VELOCITY

_MARK = "_act_velocity_wrapped"


def install() -> None:
    """Wraps ``lerobot.datasets.factory.resolve_delta_timestamps`` once (idempotent)."""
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
