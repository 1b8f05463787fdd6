"""Bad datasets fail before training starts, with errors naming the feature and frame."""

from __future__ import annotations

import math

import pytest
from helpers import copy_dataset, drop_feature, run_train, set_info_shape, set_value, tiny_config

from lerobot_policy_act_velocity import (
    DatasetValidationError,
    FeatureShapeError,
    MissingFeatureError,
    NonFiniteValueError,
)

CAMERA = "observation.images.front"


def make(root, config=None):
    from lerobot.datasets import LeRobotDatasetMetadata
    from lerobot.policies.factory import make_policy

    return make_policy(config or tiny_config(), ds_meta=LeRobotDatasetMetadata(f"local/{root.name}", root=root))


@pytest.fixture
def dataset(rust_dataset, tmp_path):
    return copy_dataset(rust_dataset, tmp_path / "dataset")


def test_errors_are_value_errors():
    for cls in (MissingFeatureError, FeatureShapeError, NonFiniteValueError):
        assert issubclass(cls, DatasetValidationError) and issubclass(cls, ValueError)


def test_the_recorded_dataset_passes(dataset):
    policy = make(dataset)
    assert policy.dataset_report.recorded_velocity
    assert policy.dataset_report.cameras == [CAMERA]


@pytest.mark.parametrize("key", ["observation.state", "action", CAMERA])
def test_missing_feature(dataset, key):
    drop_feature(dataset, key)
    named = "a camera" if key == CAMERA else f"'{key}'"
    with pytest.raises(MissingFeatureError, match=named):
        make(dataset)


def test_state_and_action_sizes_differ(dataset):
    set_info_shape(dataset, "action", [6])
    with pytest.raises(FeatureShapeError, match=r"'observation.state' has 7 values but 'action' has 6"):
        make(dataset)


def test_velocity_size_differs_from_action(dataset):
    set_info_shape(dataset, "action.velocity", [6])
    with pytest.raises(FeatureShapeError, match=r"'action.velocity' has 6 values but 'action' has 7"):
        make(dataset)


def test_config_state_size_differs(dataset):
    from lerobot.configs.types import FeatureType, PolicyFeature

    config = tiny_config(input_features={"observation.state": PolicyFeature(FeatureType.STATE, (6,))})
    with pytest.raises(FeatureShapeError, match=r"config's input feature 'observation.state' has shape \[6\]"):
        make(dataset, config)


def test_config_camera_size_differs(dataset):
    from lerobot.configs.types import FeatureType, PolicyFeature

    config = tiny_config(
        input_features={
            "observation.state": PolicyFeature(FeatureType.STATE, (7,)),
            CAMERA: PolicyFeature(FeatureType.VISUAL, (3, 10, 10)),
        }
    )
    with pytest.raises(FeatureShapeError, match=rf"config's camera '{CAMERA}' has shape \[3, 10, 10\]"):
        make(dataset, config)


@pytest.mark.parametrize("key", ["action", "observation.state", "action.velocity"])
@pytest.mark.parametrize("value", [math.nan, math.inf])
def test_non_finite_frame(dataset, key, value):
    set_value(dataset, key, episode=1, frame=3, element=2, value=value)
    with pytest.raises(NonFiniteValueError, match=rf"feature '{key}' .* at episode 1, frame 3 \(element 2"):
        make(dataset)


def test_lerobot_train_stops_before_the_first_step(dataset, tmp_path):
    set_value(dataset, "action", episode=0, frame=3, element=0, value=math.nan)
    run = run_train(dataset, tmp_path / "out", steps=1)
    assert run.returncode != 0
    assert "NonFiniteValueError" in run.log and "feature 'action'" in run.log and "episode 0, frame 3" in run.log
    assert "step:1 " not in run.log and not (tmp_path / "out" / "checkpoints").exists()
