"""Pre/post processors of ``act_velocity``: LeRobot's default pipelines (as ACT), with one
difference in the preprocessor's input converter.

LeRobot's ``batch_to_transition`` keeps ``action``, ``observation.*``, ``*_is_pad`` and a
fixed list of keys, so a batch's ``action.velocity`` would never reach ``forward``. The
preprocessor built here converts with :func:`batch_to_transition_keeping_velocity`, which
also carries ``action.velocity`` (as complementary data; ``transition_to_batch`` flattens
it back into the batch). The velocity is left in physical units here: the
``NormalizerProcessorStep`` only touches observations and ``action``; the policy
normalises it with the ``action.velocity`` stats.

The steps and their order are LeRobot's (rename -> batch -> device -> normalizer; post:
unnormalizer -> cpu), so the saved files are named as ACT's:
``policy_preprocessor_step_3_normalizer_processor.safetensors`` and
``policy_postprocessor_step_0_unnormalizer_processor.safetensors`` (all dataset stats,
``action.velocity.*`` included). The converter is not serialised; a pipeline reloaded with
``from_pretrained`` uses the stock one, which is right for inference (no velocity input).
"""

from __future__ import annotations

from typing import Any

import torch

from lerobot.lerobot_types import TransitionKey
from lerobot.processor import (
    PolicyAction,
    PolicyProcessorPipeline,
    make_default_pre_post_processors,
)
from lerobot.processor.converters import batch_to_transition

from .configuration_act_velocity import ACTVelocityConfig

from .features import ACTION_VELOCITY


def batch_to_transition_keeping_velocity(batch: dict[str, Any]):
    """``batch_to_transition`` that also keeps ``action.velocity`` (complementary data)."""
    transition = batch_to_transition(batch)
    if ACTION_VELOCITY in batch:
        comp = dict(transition.get(TransitionKey.COMPLEMENTARY_DATA) or {})
        comp[ACTION_VELOCITY] = batch[ACTION_VELOCITY]
        transition[TransitionKey.COMPLEMENTARY_DATA] = comp
    return transition


def make_act_velocity_pre_post_processors(
    config: ACTVelocityConfig,
    dataset_stats: dict[str, dict[str, torch.Tensor]] | None = None,
) -> tuple[
    PolicyProcessorPipeline[dict[str, Any], dict[str, Any]],
    PolicyProcessorPipeline[PolicyAction, PolicyAction],
]:
    """ACT's processors; with ``use_velocity_head`` the preprocessor keeps ``action.velocity``."""
    pre, post = make_default_pre_post_processors(config, dataset_stats, normalizer_device=config.device)
    if config.use_velocity_head:
        pre.to_transition = batch_to_transition_keeping_velocity
    return pre, post
