"""The robot configuration's [gripper] section: what the hand can hold."""

from __future__ import annotations

import pytest

from executive.config import robot_config
from scorers.errors import ConfigError
from scorers.graspability import Gripper


def test_the_default_gripper_is_a_pandas():
    assert robot_config("sim").gripper == Gripper()
    assert Gripper().max_width == pytest.approx(0.075)


def test_a_wider_hand_is_configured():
    config = robot_config("sim", {"gripper": {"max_width": 0.12, "pad": 0.02}}, source="r.toml")
    assert config.gripper.max_width == pytest.approx(0.12)
    assert config.gripper.pad == pytest.approx(0.02)


@pytest.mark.parametrize(
    ("section", "message"),
    [
        ({"max_width": "wide"}, r"r.toml: \[gripper\] max_width must be a number"),
        ({"max_width": -0.1}, r"r.toml: \[gripper\]: gripper: need max_width > 0"),
        ({"fingers": 2}, r"r.toml: \[gripper\] has unknown setting\(s\) fingers"),
    ],
)
def test_bad_gripper_settings_are_named(section, message):
    with pytest.raises(ConfigError, match=message):
        robot_config("sim", {"gripper": section}, source="r.toml")
