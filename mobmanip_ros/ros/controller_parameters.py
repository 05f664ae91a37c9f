"""hybrid_controller's parameters: declared once, with descriptions, ranges and the node's defaults (the rest of
the package's defaults come from the objects they configure: ``StackOptions``, ``SupervisorSettings``)."""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from mobmanip_ros.control.stack import HOLD_ERROR_SPAN, HOLD_RATE_SPAN, StackOptions
from mobmanip_ros.control.supervisor import SupervisorSettings
from mobmanip_ros.core.controller_settings import (
    FEEDBACK_INERTIA,
    FEEDBACK_INERTIAS,
    LAW,
    SMC_POSTURE,
    ControllerSettings,
)
from mobmanip_ros.core.controllers import MODES
from mobmanip_ros.core.sliding_mode import SlidingModeGains
from mobmanip_ros.ros.parameters import CAN_SPECS, ParameterSpec

DEFAULT = ControllerSettings(feedback_inertia="coupled",
                             sliding=replace(SlidingModeGains(), boundary_layer=1.0, integral_gain=300.0))
"""The node's defaults: the paper's §5 gains with the robot's extensions (docs/paper-mapping.md §4.2 item 10),
so that a node started without config/hybrid_controller.yaml is not the combination that chatters at 3 ms."""
G, S, O = DEFAULT.sliding, SupervisorSettings(), StackOptions()  # noqa: E741 - the defaults' sources
TWO_PI = 2.0 * np.pi
SPECS = CAN_SPECS + [
    ParameterSpec(LAW, "hybrid", f"control law, one of {MODES}"),
    ParameterSpec(FEEDBACK_INERTIA, DEFAULT.feedback_inertia, f"the hybrid law's feedback inertia, one of "
                  f"{FEEDBACK_INERTIAS}: Eq. 11's block-diagonal, or the whole body's (core/coupled_inertia.py)"),
    ParameterSpec("identified_parameters", "", "identified-arm YAML for the feed-forward; empty: nominal model"),
    ParameterSpec("smc.alpha", G.alpha, "Eq. 43 alpha", 1e-6, 1e4, tunable=True),
    ParameterSpec("smc.beta", G.beta, "Eq. 43 beta", 1e-6, 1e4, tunable=True),
    ParameterSpec("smc.gamma", G.gamma, "Eq. 43 gamma (> 1)", 1.000001, 10.0, tunable=True),
    ParameterSpec("smc.rho", G.rho, "Eq. 43 rho (0 < rho < 1)", 1e-6, 0.999999, tunable=True),
    ParameterSpec("smc.k0", G.k0, "Eq. 44 switching gain K0 (rad/s^2)", 0.0, 1e4, tunable=True),
    ParameterSpec("smc.kp", G.kp, "Eq. 44 reaching gain k_p (1/s)", 0.0, 1e4, tunable=True),
    ParameterSpec("smc.kd", G.kd, "Eq. 44 damping k_D (1/s)", 0.0, 1e4, tunable=True),
    ParameterSpec("smc.boundary_layer", G.boundary_layer, "sat(s/Phi) boundary layer Phi (rad/s)", 1e-6, 100.0,
                  tunable=True),
    ParameterSpec("smc.epsilon", G.epsilon, "error below which sig(e)^rho turns linear (rad)", 1e-9, 1.0,
                  tunable=True),
    ParameterSpec("smc.integral_gain", G.integral_gain, "k_I of the surface's conditional integral (1/s^2; an "
                  "extension beyond the paper, core/sliding_mode.py; 0: off)", 0.0, 1e5, tunable=True),
    ParameterSpec("smc.integral_limit", G.integral_limit, "share of each actuator's effort limit the surface "
                  "integral may hold (0-1)", 0.0, 1.0, tunable=True),
    ParameterSpec("smc.error_rate_filter", G.error_rate_filter, "time constant of the low-pass on the error rate "
                  "the sliding-mode law uses (s; an extension, core/sliding_mode.py; 0: off)", 0.0, 0.05,
                  tunable=True),
    ParameterSpec(SMC_POSTURE, list(DEFAULT.smc_inertia_posture), "arm posture whose inertia diagonal scales plain "
                  "SMC (rad); empty: robot.yaml's arm.home_posture", -TWO_PI, TWO_PI, length=6, array_of=float,
                  empty_allowed=True),
    ParameterSpec("pid.kp", list(DEFAULT.pid.kp), "PID K_p (N m/rad)", 0.0, 1e5, length=10, tunable=True),
    ParameterSpec("pid.ki", list(DEFAULT.pid.ki), "PID K_i (N m/(rad s))", 0.0, 1e5, length=10, tunable=True),
    ParameterSpec("pid.kd", list(DEFAULT.pid.kd), "PID K_d (N m s/rad)", 0.0, 1e5, length=10, tunable=True),
    ParameterSpec("pid.integral_limit", list(DEFAULT.pid.integral_limit), "PID integral clamp (N m)", 0.0, 1e5,
                  length=10, tunable=True),
    ParameterSpec("pid.derivative_filter", DEFAULT.pid.derivative_filter, "time constant of the low-pass on the "
                  "error rate of the PID's K_d term (s; 0: off)", 0.0, 0.05, tunable=True),
    ParameterSpec("pid.feedforward", DEFAULT.pid_feedforward, "add the model's feed-forward (Fig. 5's, the hybrid "
                  "law's) to the PID: §5's PID + feed-forward baseline"),
    ParameterSpec("max_state_age", S.max_state_age, "state older than this (s) brakes the robot", 0.001, 10.0),
    ParameterSpec("max_reference_age", S.max_reference_age, "reference older than this (s) triggers the safe "
                  "command", 0.001, 10.0),
    ParameterSpec("safe_mode", S.safe_mode, "on a stale reference: hold (stop, then PD to the pose) or brake"),
    ParameterSpec("max_sample_gap", S.max_sample_gap, "a sample this long (s) after the one before, or this old "
                  "when its cycle runs, means the loop stalled: hold, then resume (control/supervisor.py)",
                  0.001, 10.0),
    ParameterSpec("resume_periods", S.resume_periods, "on-time samples after a stall before tracking resumes",
                  1, 100000),
    ParameterSpec("settle_tolerance", S.settle_tolerance, "after a fresh arming the law holds the armed pose "
                  "until every arm joint is this close (rad) for 10 samples and a fresh reference came "
                  "(control/settling.py)", 1e-5, 0.1),
    ParameterSpec("settle_timeout", S.settle_timeout, "longest wait (s) for the arm to come within "
                  "settle_tolerance before the ordinary modes take over; 0: no settling", 0.0, 60.0),
    ParameterSpec("hold.kp", list(O.hold_kp), "hold stiffness (N m/rad; at most the effort limit per "
                  f"{HOLD_ERROR_SPAN} rad)", 0.0, 1e5, length=10, tunable=True),
    ParameterSpec("hold.kd", list(O.hold_kd), "hold damping (N m s/rad; at most the effort limit per "
                  f"{HOLD_RATE_SPAN} rad/s)", 0.0, 1e5, length=10, tunable=True),
    ParameterSpec("wheel_stop_deceleration", O.wheel_stop_deceleration, "wheel deceleration of every stop "
                  "(rad/s^2; 1 m/s^2 at the rim)", 0.1, 1000.0),
    ParameterSpec("joint_stop_deceleration", O.joint_stop_deceleration, "arm joint deceleration of a hold's stop "
                  "(rad/s^2)", 0.1, 1000.0),
    ParameterSpec("reference_wheel_acceleration_limit", O.reference_wheel_acceleration_limit, "largest wheel "
                  "reference acceleration the law tracks (rad/s^2; twice the planner's default)", 0.1, 1000.0),
    ParameterSpec("reference_joint_acceleration_limit", O.reference_joint_acceleration_limit, "largest arm joint "
                  "reference acceleration the law tracks (rad/s^2; twice the planner's default)", 0.1, 1000.0),
    ParameterSpec("rearm_periods", S.rearm_periods, "consecutive periods of trusted inputs before the drives "
                  "re-arm", 1, 100000),
    ParameterSpec("max_failed_send_periods", S.max_failed_send_periods, "consecutive periods with a failed CAN "
                  "send that make a fault", 1, 100000),
    ParameterSpec("diagnostics_rate", 5.0, "rate of /diagnostics (Hz)", 0.1, 100.0),
    ParameterSpec("control_process", True, "run the control loop in a child process that makes no middleware call "
                  "(control/isolated.py; needs a bus another process can open: socketcan or unix); false, or the "
                  "in-process virtual bus, runs it on this node's threads"),
    ParameterSpec("watchdog_rate", 50.0, "rate of the check that runs the safe command when feedback stops (Hz)",
                  1.0, 2000.0),
]
RENAMED = {"mode": LAW, "smc_inertia_posture": SMC_POSTURE,
           **{old: f"smc.{old}" for old in ("alpha", "beta", "gamma", "rho", "k0", "kp", "kd", "boundary_layer",
                                             "epsilon")},
           **{f"pid_{name}": f"pid.{name}" for name in ("kp", "ki", "kd", "integral_limit")},
           "hold_kp": "hold.kp", "hold_kd": "hold.kd", "enable_on_start": "initial_state (lifecycle)"}
"""Parameters of earlier releases: set in a params file they would be ignored without a word, so they are
refused with their new name."""


