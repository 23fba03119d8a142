"""The ROS 1 node binds loopback unless ROS_IP / ROS_HOSTNAME says otherwise (issue 22)."""

from __future__ import annotations

from phri_intent.runtime.ros import LOOPBACK_ROS_IP, loopback_by_default


def test_loopback_when_nothing_is_set() -> None:
    env: dict[str, str] = {"ROS_MASTER_URI": "http://localhost:11311"}
    assert loopback_by_default(env) == LOOPBACK_ROS_IP == "127.0.0.1"
    assert env["ROS_IP"] == "127.0.0.1"


def test_an_explicit_choice_is_kept() -> None:
    for given in ({"ROS_IP": "192.168.1.10"}, {"ROS_HOSTNAME": "robot-pc"}):
        env = dict(given)
        assert loopback_by_default(env) is None
        assert env == given


def test_an_empty_variable_counts_as_unset() -> None:
    env = {"ROS_IP": ""}
    assert loopback_by_default(env) == "127.0.0.1" and env["ROS_IP"] == "127.0.0.1"
