"""URDF of the whole robot generated from the robot description, for RViz and Foxglove.

Links: ``base_link`` (platform body), four continuous wheel joints (axis +y,
positive = rolling forward), ``arm_base`` at the mount, ``<joint>_link`` per
arm joint (frame = the joint's frame of ``robot_model``), ``flange`` and
``tcp``. The platform's mass of Table 2 includes its wheels, so ``base_link``
carries that mass less the four wheels. The URDF cannot express mecanum
rollers: the wheels are plain discs there; Eq. 1 lives in ``core.mecanum``. Nor
has URDF a field for rotor inertia reflected through a gear (pinocchio's
armature): that stays in robot.yaml.
"""
from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pinocchio as pin

from mobmanip_ros.core.mecanum import CONTACT_SIGN
from mobmanip_ros.core.robot_config import RobotConfig
from mobmanip_ros.core.robot_model import (
    ARM_BASE_FRAME,
    FLANGE_FRAME,
    TCP_FRAME,
    arm_dh_transforms,
    arm_link_inertia,
    placement_se3,
)

_FMT = "{:.17g}"


def _vec(values: np.ndarray) -> str:
    return " ".join(_FMT.format(float(v)) for v in values)


def _origin(parent: ET.Element, transform: pin.SE3) -> None:
    ET.SubElement(parent, "origin", xyz=_vec(transform.translation), rpy=_vec(pin.rpy.matrixToRpy(transform.rotation)))


def _inertial(link: ET.Element, inertia: pin.Inertia) -> None:
    el = ET.SubElement(link, "inertial")
    ET.SubElement(el, "origin", xyz=_vec(inertia.lever), rpy="0 0 0")
    ET.SubElement(el, "mass", value=_FMT.format(inertia.mass))
    i = inertia.inertia
    ET.SubElement(el, "inertia", **{k: _FMT.format(i[r, c]) for k, (r, c) in {
        "ixx": (0, 0), "ixy": (0, 1), "ixz": (0, 2), "iyy": (1, 1), "iyz": (1, 2), "izz": (2, 2)}.items()})


def _visual(link: ET.Element, geometry: str, transform: pin.SE3 | None = None, **size: str) -> None:
    el = ET.SubElement(link, "visual")
    if transform is not None:
        _origin(el, transform)
    ET.SubElement(ET.SubElement(el, "geometry"), geometry, **size)


def _joint(robot: ET.Element, name: str, kind: str, parent: str, child: str, origin: pin.SE3,
           axis: str | None = None, limits: dict[str, float] | None = None) -> None:
    el = ET.SubElement(robot, "joint", name=name, type=kind)
    ET.SubElement(el, "parent", link=parent)
    ET.SubElement(el, "child", link=child)
    _origin(el, origin)
    if axis is not None:
        ET.SubElement(el, "axis", xyz=axis)
    if limits is not None:
        ET.SubElement(el, "limit", **{k: _FMT.format(v) for k, v in limits.items()})


def wheel_link_inertia(cfg: RobotConfig) -> pin.Inertia:
    """A wheel as a solid disc, axle along y."""
    p = cfg.platform
    transverse = p.wheel_mass * (3 * p.wheel_radius**2 + p.wheel_width**2) / 12.0
    return pin.Inertia(p.wheel_mass, np.zeros(3), np.diag([transverse, p.wheel_inertia, transverse]))


def robot_urdf(cfg: RobotConfig, name: str = "mobmanip") -> str:
    """The URDF text of the robot described by ``cfg``."""
    p = cfg.platform
    robot = ET.Element("robot", name=name)
    base = ET.SubElement(robot, "link", name="base_link")
    body_mass = p.mass - 4 * p.wheel_mass
    box = np.diag([body_mass * (p.width**2 + p.height**2), body_mass * (p.length**2 + p.height**2),
                   body_mass * (p.length**2 + p.width**2)]) / 12.0
    _inertial(base, pin.Inertia(body_mass, np.asarray(p.center_of_mass, dtype=float), box))
    _visual(base, "box", pin.SE3(np.eye(3), np.array([0.0, 0.0, p.height / 2 + p.wheel_radius / 2])),
            size=_vec([p.length, p.width, p.height - p.wheel_radius]))
    disc = pin.SE3(pin.utils.rotate("x", np.pi / 2), np.zeros(3))
    for name_i, sign in zip(p.wheel_names, CONTACT_SIGN, strict=True):
        link = name_i.removesuffix("_joint") + "_link"
        ET.SubElement(robot, "link", name=link)
        wheel = robot.find(f"link[@name='{link}']")
        _inertial(wheel, wheel_link_inertia(cfg))
        _visual(wheel, "cylinder", disc, radius=_FMT.format(p.wheel_radius), length=_FMT.format(p.wheel_width))
        centre = np.array([sign[0] * p.half_wheelbase, sign[1] * p.half_track, p.wheel_radius])
        _joint(robot, name_i, "continuous", "base_link", link, pin.SE3(np.eye(3), centre), axis="0 1 0",
               limits={"effort": p.wheel_effort_limit, "velocity": p.wheel_velocity_limit})
    ET.SubElement(robot, "link", name=ARM_BASE_FRAME)
    _joint(robot, "arm_mount_joint", "fixed", "base_link", ARM_BASE_FRAME, placement_se3(cfg.arm.mount))
    arm = cfg.arm
    dh = arm_dh_transforms(arm)
    parent, origin = ARM_BASE_FRAME, pin.SE3.Identity()
    for i, joint in enumerate(arm.joint_names):
        link = joint.removesuffix("_joint") + "_link"
        el = ET.SubElement(robot, "link", name=link)
        _inertial(el, arm_link_inertia(arm, i))
        _joint(robot, joint, "revolute", parent, link, origin, axis="0 0 1",
               limits={"lower": -arm.position_limit[i], "upper": arm.position_limit[i],
                       "effort": arm.effort_limit[i], "velocity": arm.velocity_limit[i]})
        parent, origin = link, dh[i]
    ET.SubElement(robot, "link", name=FLANGE_FRAME)
    _joint(robot, "flange_joint", "fixed", parent, FLANGE_FRAME, origin)
    ET.SubElement(robot, "link", name=TCP_FRAME)
    _joint(robot, "tcp_joint", "fixed", FLANGE_FRAME, TCP_FRAME, placement_se3(arm.tcp))
    ET.indent(robot)
    return '<?xml version="1.0"?>\n' + ET.tostring(robot, encoding="unicode") + "\n"
