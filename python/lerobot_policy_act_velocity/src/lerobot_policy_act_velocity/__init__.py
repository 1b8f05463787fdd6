"""LeRobot policy plugin ``act_velocity``: ACT with a velocity head (TONAV-rs).

Importing the package (LeRobot's ``register_third_party_plugins`` does it for every
installed ``lerobot_policy_*`` distribution) registers the policy type ``act_velocity`` and
installs its LeRobot patches (:mod:`.patches`: ``action.velocity`` gets ``action``'s frame
offsets, for this policy type only; with ``TONAV_CACHE_FRAMES=1``, camera-free datasets keep
their built frames in memory).
"""

from . import patches as _patches
from .configuration_act_velocity import ACTVelocityConfig
from .dataset_checks import (
    DatasetValidationError,
    FeatureShapeError,
    MissingFeatureError,
    NonFiniteValueError,
)
from .losses import LossTerms, policy_loss
from .modeling_act_velocity import ACTVelocityPolicy
from .processor_act_velocity import make_act_velocity_pre_post_processors

_patches.install()

__version__ = "0.1.0"

__all__ = [
    "ACTVelocityConfig",
    "ACTVelocityPolicy",
    "DatasetValidationError",
    "FeatureShapeError",
    "LossTerms",
    "MissingFeatureError",
    "NonFiniteValueError",
    "make_act_velocity_pre_post_processors",
    "policy_loss",
]
