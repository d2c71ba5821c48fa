"""contrack.robot: the xArm7 + XHAND1 embodiment.

* :mod:`contrack.robot.spec`: joint names, limits, frames, gains (pure data, no MuJoCo import);
* :mod:`contrack.robot.model_data`: kinematic / inertial / collision tables of the model;
* :mod:`contrack.robot.mjcf`: the MuJoCo model builder (``MjSpec``) and the contact bit scheme;
* :mod:`contrack.robot.scene`: the clip scene (one arm per hand + ground) and its index layout;
* :mod:`contrack.robot.kinematics`: forward kinematics of palm and fingertips;
* :mod:`contrack.robot.fk_report`: palm and fingertip positions at one frame of a clip file (``contrack robot fk``).

The MuJoCo-backed names below are imported lazily, so ``import contrack.robot.spec`` stays light.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "RobotModelConfig": "mjcf",
    "add_arm_hand": "mjcf",
    "robot_spec": "mjcf",
    "ROBOT_CONTYPE": "mjcf",
    "ROBOT_CONAFFINITY": "mjcf",
    "OBJECT_CONTYPE": "mjcf",
    "OBJECT_CONAFFINITY": "mjcf",
    "VISUAL_GROUP": "mjcf",
    "COLLISION_GROUP": "mjcf",
    "PhysicsOptions": "scene",
    "RobotLayout": "scene",
    "BoundLayout": "scene",
    "build_robot_spec": "scene",
    "add_free_body": "scene",
    "object_contact_kwargs": "scene",
    "FKResult": "kinematics",
    "RobotKinematics": "kinematics",
}

__all__ = list(_EXPORTS)


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'contrack.robot' has no attribute {name!r}")
    value = getattr(importlib.import_module(f"contrack.robot.{module}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
