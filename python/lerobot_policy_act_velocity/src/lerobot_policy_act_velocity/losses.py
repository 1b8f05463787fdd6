"""The training objective of the action-velocity chunk policy (the paper's "Loss Functions").

    L = L_pos + lambda_v * L_vel + lambda_c * L_con + beta * L_KL

The definitions match ``tonav-policy/src/losses.rs`` (``policy_loss``) term by term; the
shared fixture ``tonav-policy/tests/loss_fixture.json`` is checked by both test suites.

- ``L_pos``: L1 between predicted and label positions, masked exactly as LeRobot's ACT
  ``l1_loss``: ``sum(|err| * valid) / max(1, valid_steps * joints)``.
- ``L_vel``: the same masked L1 on velocities.
- ``L_con``: over the steps ``h`` where both ``h`` and ``h + 1`` are valid,
  ``sum_j |(q_(h+1) - q_h) / dt - qd_h|``, averaged over those (batch, h) terms
  (0 when there are none). Computed on the *predictions* only.
- ``L_KL``: ``mean_b sum_l -0.5 (1 + log sigma^2 - mu^2 - sigma^2)`` as LeRobot's
  ``mean_kld``; 0 without a posterior.

All chunk tensors are ``(batch, steps, joints)``; ``is_pad`` is ``(batch, steps)`` bool,
True past the episode end (LeRobot's ``action_is_pad``), or None.
"""

from __future__ import annotations

from typing import NamedTuple

import torch
from torch import Tensor

DEFAULT_VELOCITY_WEIGHT = 0.1
DEFAULT_CONSISTENCY_WEIGHT = 0.1
DEFAULT_KL_WEIGHT = 10.0
DEFAULT_DT_S = 1.0 / 30.0


class LossTerms(NamedTuple):
    """The four terms and their weighted sum (0-d tensors, differentiable)."""

    position: Tensor
    velocity: Tensor
    consistency: Tensor
    kl: Tensor
    total: Tensor


def _valid_mask(like: Tensor, is_pad: Tensor | None) -> Tensor:
    """(batch, steps, 1) mask of valid steps, as LeRobot's ``~action_is_pad.unsqueeze(-1)``."""
    if is_pad is None:
        return torch.ones(like.shape[:-1] + (1,), dtype=torch.bool, device=like.device)
    return ~is_pad.to(torch.bool).unsqueeze(-1)


def masked_l1(prediction: Tensor, label: Tensor, is_pad: Tensor | None = None) -> Tensor:
    """Mean absolute error over the valid elements, exactly as LeRobot ACT's ``l1_loss``.

    ``(|label - prediction| * valid).sum() / (valid_steps * joints).clamp_min(1)``.
    """
    abs_err = torch.nn.functional.l1_loss(label, prediction, reduction="none")
    valid = _valid_mask(abs_err, is_pad)
    num_valid = valid.sum() * abs_err.shape[-1]
    return (abs_err * valid).sum() / num_valid.clamp_min(1)


def consistency_loss(
    predicted_position: Tensor,
    predicted_velocity: Tensor,
    is_pad: Tensor | None = None,
    dt_s: float = DEFAULT_DT_S,
) -> Tensor:
    """``L_con``: the mean over (batch, h) with h and h+1 valid of
    ``sum_j |(q_(h+1) - q_h) / dt - qd_h|``; 0 when no such pair exists (or steps < 2)."""
    if not dt_s > 0.0:
        raise ValueError(f"consistency dt_s must be > 0, got {dt_s}")
    if predicted_position.shape[1] < 2:
        return predicted_position.sum() * 0.0 + predicted_velocity.sum() * 0.0
    slope = (predicted_position[:, 1:] - predicted_position[:, :-1]) / dt_s
    residual = (slope - predicted_velocity[:, :-1]).abs().sum(-1)  # (batch, steps - 1)
    if is_pad is None:
        pair_valid = torch.ones_like(residual, dtype=torch.bool)
    else:
        valid = ~is_pad.to(torch.bool)
        pair_valid = valid[:, 1:] & valid[:, :-1]
    return (residual * pair_valid).sum() / pair_valid.sum().clamp_min(1)


def kl_divergence(mu: Tensor | None, log_sigma_x2: Tensor | None) -> Tensor | None:
    """LeRobot ACT's ``mean_kld``: mean over the batch of the sum over latent dims of
    ``-0.5 (1 + log sigma^2 - mu^2 - exp(log sigma^2))``. None (no posterior) -> None."""
    if mu is None or log_sigma_x2 is None or mu.numel() == 0:
        return None
    return (-0.5 * (1 + log_sigma_x2 - mu.pow(2) - log_sigma_x2.exp())).sum(-1).mean()


def policy_loss(
    predicted_position: Tensor,
    predicted_velocity: Tensor,
    label_position: Tensor,
    label_velocity: Tensor,
    is_pad: Tensor | None,
    mu: Tensor | None,
    log_sigma_x2: Tensor | None,
    velocity: float = DEFAULT_VELOCITY_WEIGHT,
    consistency: float = DEFAULT_CONSISTENCY_WEIGHT,
    kl: float = DEFAULT_KL_WEIGHT,
    dt_s: float = DEFAULT_DT_S,
    *,
    consistency_position: Tensor | None = None,
    consistency_velocity: Tensor | None = None,
) -> LossTerms:
    """Every term of the objective and ``total = pos + velocity*vel + consistency*con + kl*KL``.

    ``consistency_position`` / ``consistency_velocity``: the predictions in the units the
    consistency relation holds in (rad, rad/s), when ``predicted_*`` are normalised; by
    default ``L_con`` uses ``predicted_position`` / ``predicted_velocity``. ``mu`` /
    ``log_sigma_x2`` None or empty: no KL term (``kl`` term 0).
    """
    for name, value in (("velocity", velocity), ("consistency", consistency), ("kl", kl)):
        if not torch.isfinite(torch.as_tensor(float(value))):
            raise ValueError(f"loss weight {name} is not finite: {value}")
    shape = predicted_position.shape
    for name, t in (
        ("predicted_velocity", predicted_velocity),
        ("label_position", label_position),
        ("label_velocity", label_velocity),
    ):
        if t.shape != shape:
            raise ValueError(f"{name} has shape {tuple(t.shape)}, predicted_position {tuple(shape)}")
    if is_pad is not None and tuple(is_pad.shape) != tuple(shape[:2]):
        raise ValueError(f"is_pad has shape {tuple(is_pad.shape)}, expected {tuple(shape[:2])}")
    position_term = masked_l1(predicted_position, label_position, is_pad)
    velocity_term = masked_l1(predicted_velocity, label_velocity, is_pad)
    con_q = predicted_position if consistency_position is None else consistency_position
    con_qd = predicted_velocity if consistency_velocity is None else consistency_velocity
    consistency_term = consistency_loss(con_q, con_qd, is_pad, dt_s)
    kl_term = kl_divergence(mu, log_sigma_x2)
    total = position_term + velocity * velocity_term + consistency * consistency_term
    if kl_term is None:
        kl_term = torch.zeros((), dtype=position_term.dtype, device=position_term.device)
    else:
        total = total + kl * kl_term
    return LossTerms(position_term, velocity_term, consistency_term, kl_term, total)
