"""Whole-body kinematics: world -> platform -> arm base -> TCP (Eq. 6-7) and J_MM (Eq. 13, 17-18).

Actuator order is the robot's: wheel rates A-D (rad/s), then arm joint rates
(rad/s). Task-space velocities are the TCP's linear and angular velocity in
``odom`` axes (pinocchio's LOCAL_WORLD_ALIGNED).
"""
from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from mobmanip_ros.core.errors import finite_vector
from mobmanip_ros.core.mecanum import MecanumKinematics
from mobmanip_ros.core.robot_model import RobotModel

N_WHEELS = 4
N_ARM = 6
N_ACTUATORS = N_WHEELS + N_ARM


def planar_rotation(yaw: float) -> NDArray[np.float64]:
    """3x3 map of body twist (v_x, v_y, omega) to world rates (x_dot, y_dot, yaw_dot)."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


class WholeBodyKinematics:
    """Forward kinematics and Jacobians of the mobile manipulator on one RobotModel."""

    def __init__(self, model: RobotModel, mecanum: MecanumKinematics) -> None:
        self._model = model
        self._pin = model.whole_body
        self._data = model.whole_body_data
        self._arm = model.arm
        self._arm_data = model.arm_data
        self.mecanum = mecanum
        # For the unchecked methods (the planner's hot path): constants looked up once, a configuration buffer.
        self._tcp_frame = model.tcp_frame_id
        self._forward = mecanum.forward_matrix
        self._q = np.zeros(3 + N_ARM)

    @property
    def model(self) -> RobotModel:
        return self._model

    def _configuration(self, base_pose: ArrayLike, q_arm: ArrayLike) -> NDArray[np.float64]:
        return np.concatenate([finite_vector("base_pose", base_pose, 3), finite_vector("q_arm", q_arm, N_ARM)])

    def arm_tcp_pose(self, q_arm: ArrayLike) -> pin.SE3:
        """Eq. 6: ^R T_T, the TCP in the arm base frame (DH frame 0)."""
        q = finite_vector("q_arm", q_arm, N_ARM)
        pin.framesForwardKinematics(self._arm, self._arm_data, q)
        return self._arm_data.oMf[self._model.arm_tcp_frame_id].copy()

    def tcp_pose(self, base_pose: ArrayLike, q_arm: ArrayLike) -> pin.SE3:
        """Eq. 7: ^W T_T = ^W T_M ^M T_R ^R T_T, the TCP in ``odom`` for platform pose (x, y, yaw)."""
        pin.framesForwardKinematics(self._pin, self._data, self._configuration(base_pose, q_arm))
        return self._data.oMf[self._model.tcp_frame_id].copy()

    def configuration_jacobian(self, base_pose: ArrayLike, q_arm: ArrayLike) -> NDArray[np.float64]:
        """6x9 TCP Jacobian w.r.t. (x, y, yaw, q_arm) rates, odom axes."""
        q = self._configuration(base_pose, q_arm)
        return pin.computeFrameJacobian(self._pin, self._data, q, self._model.tcp_frame_id,
                                        pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)

    def actuator_to_configuration_rates(self, yaw: float) -> NDArray[np.float64]:
        """9x10 map of actuator rates (wheels A-D, arm) to (x_dot, y_dot, yaw_dot, q_dot_arm): Eq. 13 in odom."""
        out = np.zeros((3 + N_ARM, N_ACTUATORS))
        out[:3, :N_WHEELS] = planar_rotation(yaw) @ self.mecanum.forward_matrix
        out[3:, N_WHEELS:] = np.eye(N_ARM)
        return out

    def whole_body_jacobian(self, base_pose: ArrayLike, q_arm: ArrayLike) -> NDArray[np.float64]:
        """Eq. 18: J_MM = [J(phi) J_c, J_we(q)], 6x10, TCP twist (odom axes) per actuator rate."""
        base = finite_vector("base_pose", base_pose, 3)
        return self.configuration_jacobian(base, q_arm) @ self.actuator_to_configuration_rates(base[2])

    def tcp_position_jacobian(self, base_pose: ArrayLike, q_arm: ArrayLike) -> NDArray[np.float64]:
        """3x10 Jacobian of R1 = TCP position (Eq. 19) w.r.t. the actuators: first rows of J_MM."""
        return self.whole_body_jacobian(base_pose, q_arm)[:3]

    def platform_pose_jacobian(self, yaw: float) -> NDArray[np.float64]:
        """3x10 Jacobian of R2 = platform (x, y, yaw) (Eq. 19) w.r.t. the actuators: [R(yaw) J_c, 0]."""
        return self.actuator_to_configuration_rates(yaw)[:3]

    def task_jacobians_unchecked(self, base_pose: NDArray[np.float64], q_arm: NDArray[np.float64]
                                 ) -> NDArray[np.float64]:
        """The 9 x 10 Jacobian of (TCP position, platform pose, TCP orientation) w.r.t. the actuators at
        (x, y, yaw, q_arm): R1 and R2 of Eq. 19 (``tcp_position_jacobian``, ``platform_pose_jacobian``), then the
        angular rows of J_MM (Eq. 18). One pinocchio pass, for the caller's finite float vectors of 3 and 6 (not
        checked: the planner's hot path). Unscaled by any traction: the planner solves in ground terms."""
        q = self._q
        q[:3] = base_pose
        q[3:] = q_arm
        jacobian = pin.computeFrameJacobian(self._pin, self._data, q, self._tcp_frame,
                                            pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        yaw = float(base_pose[2])
        c, s = math.cos(yaw), math.sin(yaw)
        out = np.zeros((9, N_ACTUATORS))
        wheels = out[3:6, :N_WHEELS]          # R2: R(yaw) J_c (Eq. 13)
        np.matmul(np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]), self._forward, out=wheels)
        tcp = jacobian[:, :3] @ wheels        # J(phi) J_c of Eq. 18
        out[:3, :N_WHEELS], out[6:, :N_WHEELS] = tcp[:3], tcp[3:]
        out[:3, N_WHEELS:], out[6:, N_WHEELS:] = jacobian[:3, 3:], jacobian[3:, 3:]
        return out

    def tcp_pose_unchecked(self, base_pose: NDArray[np.float64], q_arm: NDArray[np.float64]) -> pin.SE3:
        """``tcp_pose`` for the caller's finite float vectors of 3 and 6 (not checked), updating the TCP frame only."""
        q = self._q
        q[:3] = base_pose
        q[3:] = q_arm
        pin.forwardKinematics(self._pin, self._data, q)
        return pin.updateFramePlacement(self._pin, self._data, self._tcp_frame).copy()
