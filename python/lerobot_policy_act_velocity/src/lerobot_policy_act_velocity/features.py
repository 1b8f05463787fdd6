"""Feature keys, one definition for the plugin; the Rust side's is ``tonav_policy::features``.

``action`` and ``observation.state`` are LeRobot's own constants; ``action.velocity`` is the
recorded master velocity that ``tonav teleop --record`` writes, the velocity head's label and
output, and the prefix of its normaliser statistics in a checkpoint.
"""

from lerobot.utils.constants import ACTION, OBS_ENV_STATE, OBS_IMAGE, OBS_STATE

STATE = OBS_STATE
# What `tonav teleop --thumbnail` records: the camera's RGB-D thumbnail
# (``tonav_policy::thumbnail``), ACT's environment-state token.
ENVIRONMENT_STATE = OBS_ENV_STATE
ACTION_VELOCITY = f"{ACTION}.velocity"
ACTION_IS_PAD = f"{ACTION}_is_pad"
IMAGE_PREFIX = OBS_IMAGE

__all__ = ["ACTION", "ACTION_IS_PAD", "ACTION_VELOCITY", "ENVIRONMENT_STATE", "IMAGE_PREFIX", "STATE"]
