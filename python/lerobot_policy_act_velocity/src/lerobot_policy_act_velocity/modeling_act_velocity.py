"""``ACTVelocityPolicy``: LeRobot's ACT with a velocity head on the same decoder output.

The model is LeRobot's ``ACT`` unchanged, plus (``use_velocity_head``) one
``nn.Linear(dim_model, action_dim)`` at ``model.velocity_head``. A forward pre-hook on
``model.action_head`` captures its input, the decoder output after the decoder's final
norm, transposed to (batch, chunk, dim_model), and the velocity head is applied to that
same tensor. So ``model.safetensors`` holds ACT's tensors plus
``model.velocity_head.{weight,bias}`` and nothing else; with ``use_velocity_head=False``
it holds exactly ACT's, and ``forward`` is ACT's.

Velocities are predicted in the normalised space of ``action.velocity`` under the ACTION
normalisation mode (``normalization_mapping["ACTION"]``): with MEAN_STD,
``raw = norm * std + mean`` using ``action.velocity.{mean,std}`` (saved in
``policy_postprocessor_step_0_unnormalizer_processor.safetensors``).
"""

from __future__ import annotations

import logging
import math
from typing import Any

import torch
from torch import Tensor, nn

from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot.policies.act.modeling_act import ACTPolicy
from lerobot.processor.normalize_processor import NormalizerProcessorStep
from lerobot.utils.constants import ACTION, OBS_IMAGES

from .configuration_act_velocity import ACTVelocityConfig
from .dataset_checks import DatasetReport, check_dataset
from .losses import policy_loss
from .velocity import chunk_velocity_labels

logger = logging.getLogger(__name__)

from .features import ACTION_IS_PAD, ACTION_VELOCITY


class MissingStatsError(RuntimeError):
    """Training needs the ``action`` and ``action.velocity`` stats the policy was not given."""


def make_action_normalizer(
    stats: dict[str, dict[str, Any]] | None, norm_map: dict
) -> NormalizerProcessorStep | None:
    """A LeRobot ``NormalizerProcessorStep`` over the ``action`` and ``action.velocity``
    stats (both typed ACTION, so both use ``norm_map["ACTION"]``), for the formulas the
    processors use. None without stats."""
    if not stats:
        return None
    keep = {k: stats[k] for k in (ACTION, ACTION_VELOCITY) if k in stats}
    if not keep:
        return None
    features = {}
    for key, st in keep.items():
        ref = next(iter(v for k, v in st.items() if k != "count"))
        features[key] = PolicyFeature(type=FeatureType.ACTION, shape=tuple(torch.as_tensor(ref).shape))
    return NormalizerProcessorStep(features=features, norm_map=norm_map, stats=keep)


def transform(normalizer: NormalizerProcessorStep | None, tensor: Tensor, key: str, *, inverse: bool) -> Tensor:
    """(Un)normalises ``tensor`` as feature ``key`` (LeRobot's formulas, ACTION mode)."""
    if normalizer is None or key not in normalizer._tensor_stats:
        raise MissingStatsError(
            f"no stats for '{key}': build the policy with dataset stats (make_policy(cfg, ds_meta=...) "
            "or ACTVelocityPolicy(config, dataset_stats=...)) to train it"
        )
    return normalizer._apply_transform(tensor, key, FeatureType.ACTION, inverse=inverse)


class ACTVelocityPolicy(ACTPolicy):
    """ACT + velocity head, trained on ``L_pos + lambda_v L_vel + lambda_c L_con + beta KL``."""

    config_class = ACTVelocityConfig
    name = "act_velocity"

    def __init__(
        self,
        config: ACTVelocityConfig,
        dataset_stats: dict[str, dict[str, Any]] | None = None,
        dataset_meta: Any | None = None,
        **kwargs,
    ):
        report: DatasetReport | None = None
        if dataset_meta is not None:
            # Bad datasets fail here, before ACT is built and before the first step.
            report = check_dataset(dataset_meta, config)
            if config.use_velocity_head and not report.recorded_velocity:
                # Finite-difference labels: give them stats and an output feature, so the
                # processors save `action.velocity.*` as for a recorded velocity.
                fd_stats = report.fallback_velocity_stats
                for stats in {id(s): s for s in (dataset_meta.stats, dataset_stats) if s is not None}.values():
                    stats[ACTION_VELOCITY] = fd_stats
                if dataset_stats is None:
                    dataset_stats = dataset_meta.stats
                config.output_features[ACTION_VELOCITY] = PolicyFeature(
                    type=FeatureType.ACTION, shape=(report.action_dim,)
                )
            period = 1.0 / report.fps
            if config.use_velocity_head and not math.isclose(period, config.consistency_dt_s, rel_tol=1e-6):
                logger.warning(
                    "consistency_dt_s = %g s differs from the dataset's frame period 1/%g s",
                    config.consistency_dt_s,
                    report.fps,
                )
        super().__init__(config, **kwargs)
        self.dataset_report = report
        # fps of the finite-difference labels: the dataset's, else the consistency step's.
        self._label_fps = report.fps if report is not None else 1.0 / config.consistency_dt_s
        self._recorded_velocity = report.recorded_velocity if report is not None else None
        self._action_normalizer = make_action_normalizer(dataset_stats, config.normalization_mapping)
        self._decoder_out: Tensor | None = None
        self._capturing = False
        if config.use_velocity_head:
            self.model.velocity_head = nn.Linear(config.dim_model, config.action_feature.shape[0])
            self.model.action_head.register_forward_pre_hook(self._capture_decoder_out)

    @classmethod
    def _load_as_safetensor(cls, model, model_file: str, map_location: str, strict: bool):
        # LeRobot loads with strict=False (missing keys are only logged): a checkpoint whose
        # velocity head disagrees with its config would silently get a random head.
        from safetensors import safe_open

        with safe_open(model_file, "pt") as f:
            saved = {k for k in f.keys() if k.startswith("model.velocity_head.")}
        expected = {k for k in model.state_dict() if k.startswith("model.velocity_head.")}
        if saved != expected:
            raise ValueError(
                f"{model_file}: velocity head tensors {sorted(saved) or 'none'} do not match the config's "
                f"use_velocity_head={model.config.use_velocity_head} (expects {sorted(expected) or 'none'})"
            )
        return super()._load_as_safetensor(model, model_file, map_location, strict)

    def _capture_decoder_out(self, _module: nn.Module, args: tuple) -> None:
        if self._capturing:
            self._decoder_out = args[0]

    def _run(self, batch: dict[str, Tensor]) -> tuple[Tensor, Tensor | None, tuple]:
        """ACT's forward; the velocity head on the action head's input."""
        if self.config.image_features:
            batch = dict(batch)  # shallow copy, as ACTPolicy does
            batch[OBS_IMAGES] = [batch[key] for key in self.config.image_features]
        self._decoder_out = None
        self._capturing = self.config.use_velocity_head
        try:
            actions, posterior = self.model(batch)
        finally:
            self._capturing = False
        velocities = None
        if self.config.use_velocity_head:
            decoder_out, self._decoder_out = self._decoder_out, None
            velocities = self.model.velocity_head(decoder_out)
        return actions, velocities, posterior

    @torch.no_grad()
    def predict_action_velocity_chunk(self, batch: dict[str, Tensor]) -> tuple[Tensor, Tensor | None]:
        """(positions, velocities), each (batch, chunk, action_dim), in the normalised spaces
        of ``action`` / ``action.velocity``; velocities None without a head. Eval mode, so
        the latent is zero, as ``predict_action_chunk``."""
        self.eval()
        actions, velocities, _ = self._run(batch)
        return actions, velocities

    def velocity_labels(self, batch: dict[str, Tensor]) -> Tensor:
        """Normalised velocity labels of a (preprocessed) batch: the recorded
        ``action.velocity`` where present, else finite differences of the unnormalised
        ``action`` chunk (:func:`.velocity.chunk_velocity_labels`)."""
        action = batch[ACTION]
        if ACTION_VELOCITY in batch:
            raw = batch[ACTION_VELOCITY].to(device=action.device, dtype=action.dtype)
        elif self._recorded_velocity:
            raise RuntimeError(
                "the dataset records 'action.velocity' but the batch has none: the preprocessor was not "
                "built by make_act_velocity_pre_post_processors (lerobot-train --resume / --policy.path "
                "reload LeRobot's stock converter, which drops it). Start a fresh run instead."
            )
        else:
            q = transform(self._action_normalizer, action, ACTION, inverse=True)
            raw = chunk_velocity_labels(q, batch.get(ACTION_IS_PAD), self._label_fps)
        return transform(self._action_normalizer, raw, ACTION_VELOCITY, inverse=False)

    def forward(self, batch: dict[str, Tensor]) -> tuple[Tensor, dict]:
        if not self.config.use_velocity_head:
            return super().forward(batch)  # the position-only baseline: ACT's loss exactly
        actions_hat, velocities_hat, (mu, log_sigma_x2) = self._run(batch)
        label_velocity = self.velocity_labels(batch)
        # L_con in physical units (rad, rad/s): the relation qd = dq/dt only holds there.
        q_hat = transform(self._action_normalizer, actions_hat, ACTION, inverse=True)
        qd_hat = transform(self._action_normalizer, velocities_hat, ACTION_VELOCITY, inverse=True)
        use_kl = self.config.use_vae and log_sigma_x2 is not None
        terms = policy_loss(
            actions_hat,
            velocities_hat,
            batch[ACTION],
            label_velocity,
            batch[ACTION_IS_PAD],
            mu if use_kl else None,
            log_sigma_x2 if use_kl else None,
            velocity=self.config.velocity_loss_weight,
            consistency=self.config.consistency_loss_weight,
            kl=self.config.kl_weight,
            dt_s=self.config.consistency_dt_s,
            consistency_position=q_hat,
            consistency_velocity=qd_hat,
        )
        loss_dict = {"l1_loss": terms.position.item()}
        if use_kl:
            loss_dict["kld_loss"] = terms.kl.item()
        loss_dict["velocity_loss"] = terms.velocity.item()
        loss_dict["consistency_loss"] = terms.consistency.item()
        return terms.total, loss_dict
