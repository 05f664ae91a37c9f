"""Pinocchio models built from the validated robot description (Table 2).

Two models share one construction of the arm:

* ``arm``: the 6-DOF arm on a fixed base (DH frame 0), for Eq. 8 and Eq. 31.
* ``whole_body``: the platform as planar joints ``base_x``, ``base_y``
  (prismatic, world axes) and ``base_yaw`` (revolute z), carrying the platform
  body and the arm at its mount; its configuration is
  ``(x, y, yaw, q_1..q_6)``, for Eq. 6-7 and 18 and for the simulated plant.

Arm joints follow standard DH: joint i turns about z of DH frame i-1; the
fixed transform from joint i to joint i+1 is Rz(theta_off) Tz(d) Tx(a) Rx(alpha).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from mobmanip_ros.core.robot_config import ArmConfig, Placement, RobotConfig

BASE_JOINTS = ("base_x", "base_y", "base_yaw")
TCP_FRAME = "tcp"
FLANGE_FRAME = "flange"
ARM_BASE_FRAME = "arm_base"


def placement_se3(placement: Placement) -> pin.SE3:
    """SE3 of a config placement (xyz, rpy)."""
    return pin.SE3(pin.rpy.rpyToMatrix(*placement.rpy), np.asarray(placement.xyz, dtype=float))


def dh_link_transform(theta_offset: float, d: float, a: float, alpha: float) -> pin.SE3:
    """Fixed part of standard DH: Rz(theta_offset) Tz(d) Tx(a) Rx(alpha)."""
    rz = pin.SE3(pin.utils.rotate("z", theta_offset), np.zeros(3))
    tz = pin.SE3(np.eye(3), np.array([0.0, 0.0, d]))
    tx = pin.SE3(np.eye(3), np.array([a, 0.0, 0.0]))
    rx = pin.SE3(pin.utils.rotate("x", alpha), np.zeros(3))
    return rz * tz * tx * rx


def cylinder_inertia(mass: float, radius: float, length: float, axis: str) -> np.ndarray:
    """Rotational inertia (kg m^2) of a uniform solid cylinder about its centre, axis along x, y or z."""
    axial = 0.5 * mass * radius**2
    transverse = mass * (3.0 * radius**2 + length**2) / 12.0
    diag = np.full(3, transverse)
    diag["xyz".index(axis)] = axial
    return np.diag(diag)


def arm_link_inertia(arm: ArmConfig, i: int) -> pin.Inertia:
    """Spatial inertia of link i expressed in the frame of joint i (which moves with the link)."""
    dh_frame = arm_dh_transforms(arm)[i]
    rot_inertia = cylinder_inertia(arm.mass[i], arm.cylinder_radius[i], arm.cylinder_length[i], arm.cylinder_axis[i])
    in_dh_frame = pin.Inertia(float(arm.mass[i]), np.asarray(arm.center_of_mass[i], dtype=float), rot_inertia)
    return dh_frame.act(in_dh_frame)


def arm_dh_transforms(arm: ArmConfig) -> list[pin.SE3]:
    """Fixed transforms joint i -> DH frame i (i = 0..5), from Table 2."""
    return [dh_link_transform(arm.dh_theta_offset[i], arm.dh_d[i], arm.dh_a[i], arm.dh_alpha[i]) for i in range(6)]


def _append_arm(model: pin.Model, parent: int, mount: pin.SE3, arm: ArmConfig) -> None:
    """Append the six arm joints, their link inertias and the arm frames to ``model``."""
    model.addFrame(pin.Frame(ARM_BASE_FRAME, parent, mount, pin.FrameType.OP_FRAME))
    placement = mount
    dh = arm_dh_transforms(arm)
    for i, name in enumerate(arm.joint_names):
        parent = model.addJoint(
            parent, pin.JointModelRZ(), placement, name,
            max_effort=np.array([arm.effort_limit[i]]),
            max_velocity=np.array([arm.velocity_limit[i]]),
            min_config=np.array([-arm.position_limit[i]]),
            max_config=np.array([arm.position_limit[i]]),
        )
        model.appendBodyToJoint(parent, arm_link_inertia(arm, i), pin.SE3.Identity())
        model.armature[model.joints[parent].idx_v] = arm.rotor_inertia[i]
        placement = dh[i]
    flange = model.addFrame(pin.Frame(FLANGE_FRAME, parent, dh[5], pin.FrameType.OP_FRAME))
    model.addFrame(pin.Frame(TCP_FRAME, parent, flange, dh[5] * placement_se3(arm.tcp), pin.FrameType.OP_FRAME))


def build_arm_model(cfg: RobotConfig) -> pin.Model:
    """Arm alone on a fixed base at DH frame 0; gravity rotated into that frame by the mount."""
    model = pin.Model()
    model.name = "arm"
    _append_arm(model, 0, pin.SE3.Identity(), cfg.arm)
    mount_rotation = placement_se3(cfg.arm.mount).rotation
    model.gravity = pin.Motion(mount_rotation.T @ cfg.gravity, np.zeros(3))
    return model


def platform_body_inertia(cfg: RobotConfig) -> pin.Inertia:
    """Platform (all of Table 2's 36.7 kg, wheels included) as a uniform box at its centre of mass."""
    p = cfg.platform
    box = np.diag([
        p.mass * (p.width**2 + p.height**2) / 12.0,
        p.mass * (p.length**2 + p.height**2) / 12.0,
        p.yaw_inertia,
    ])
    return pin.Inertia(p.mass, np.asarray(p.center_of_mass, dtype=float), box)


def build_whole_body_model(cfg: RobotConfig) -> pin.Model:
    """Platform planar joints (x, y, yaw in ``odom``) carrying the platform body and the arm."""
    model = pin.Model()
    model.name = "mobile_manipulator"
    jx = model.addJoint(0, pin.JointModelPX(), pin.SE3.Identity(), BASE_JOINTS[0])
    jy = model.addJoint(jx, pin.JointModelPY(), pin.SE3.Identity(), BASE_JOINTS[1])
    jyaw = model.addJoint(jy, pin.JointModelRZ(), pin.SE3.Identity(), BASE_JOINTS[2])
    model.appendBodyToJoint(jyaw, platform_body_inertia(cfg), pin.SE3.Identity())
    model.addFrame(pin.Frame("base_link", jyaw, pin.SE3.Identity(), pin.FrameType.OP_FRAME))
    _append_arm(model, jyaw, placement_se3(cfg.arm.mount), cfg.arm)
    model.gravity = pin.Motion(np.asarray(cfg.gravity, dtype=float), np.zeros(3))
    return model


@dataclass
class RobotModel:
    """Both pinocchio models of one robot description, with their data buffers."""

    config: RobotConfig
    arm: pin.Model
    arm_data: pin.Data
    whole_body: pin.Model
    whole_body_data: pin.Data

    @classmethod
    def from_config(cls, cfg: RobotConfig) -> RobotModel:
        arm = build_arm_model(cfg)
        whole_body = build_whole_body_model(cfg)
        return cls(cfg, arm, arm.createData(), whole_body, whole_body.createData())

    @property
    def tcp_frame_id(self) -> int:
        return self.whole_body.getFrameId(TCP_FRAME)

    @property
    def arm_tcp_frame_id(self) -> int:
        return self.arm.getFrameId(TCP_FRAME)
