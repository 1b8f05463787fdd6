"""``ACTVelocityConfig``: LeRobot's ACT config with a velocity head (policy type ``act_velocity``)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from lerobot.configs.policies import PreTrainedConfig
from lerobot.policies.act.configuration_act import ACTConfig


@PreTrainedConfig.register_subclass("act_velocity")
@dataclass
class ACTVelocityConfig(ACTConfig):
    """ACT's fields and defaults (dim 512, 8 heads, 4 encoder / 1 decoder layers, latent 32,
    CVAE, AdamW lr 1e-5, weight decay 1e-4, ``kl_weight`` 10), except:

    - ``chunk_size`` = ``n_action_steps`` = 30 (the paper: 1 s at 30 Hz);
    - ``pretrained_backbone_weights`` = None: the backbone starts from random weights and
      nothing is downloaded. Pass
      ``--policy.pretrained_backbone_weights=ResNet18_Weights.IMAGENET1K_V1`` for ImageNet
      weights (torchvision downloads them from download.pytorch.org).

    New fields:

    - ``use_velocity_head``: a ``Linear(dim_model, action_dim)`` on the decoder output
      (``model.velocity_head``) predicting ``action.velocity`` in its normalised space.
      False is the position-only baseline: exactly plain ACT's model, loss and tensors.
    - ``velocity_loss_weight`` (lambda_v), ``consistency_loss_weight`` (lambda_c) and
      ``consistency_dt_s`` (the chunk step of the consistency term, s).
    """

    chunk_size: int = 30
    n_action_steps: int = 30
    pretrained_backbone_weights: str | None = None

    use_velocity_head: bool = True
    velocity_loss_weight: float = 0.1
    consistency_loss_weight: float = 0.1
    consistency_dt_s: float = 1.0 / 30.0

    def __post_init__(self):
        super().__post_init__()
        for name in ("velocity_loss_weight", "consistency_loss_weight", "kl_weight"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ValueError(f"`{name}` must be a finite number >= 0, got {value!r}")
        if not (math.isfinite(self.consistency_dt_s) and self.consistency_dt_s > 0):
            raise ValueError(f"`consistency_dt_s` must be > 0 s, got {self.consistency_dt_s!r}")
