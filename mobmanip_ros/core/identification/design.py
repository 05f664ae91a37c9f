"""The excitation experiment of Fig. 3 for this arm: its limits, length and conditioning objective (Eq. 33-37).

Both the ``excite`` tool (on the fake hardware over ROS) and the §5 experiments (offline, on the same plant)
design their excitation here, so they identify from the same kind of run.
"""
from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from mobmanip_ros.core.dynamics import ArmDynamics
from mobmanip_ros.core.identification.estimation import BaseParameters, stacked_regressor
from mobmanip_ros.core.identification.excitation import FourierExcitation, optimise_excitation

RANGE = np.array([1.2, 0.6, 0.9, 1.2, 1.2, 1.5])
"""rad each joint may move from its start (keeps the arm clear of the platform)."""
ACCELERATION = np.full(6, 6.0)
"""rad/s^2."""
PERIODS = 8
"""Periods played. ``identify`` averages and fits the first five and holds the average of the last three out.
Averaging n periods divides the noise variance on the torques by n while the motion repeats: the shoulder
pan, with no gravity, has the least signal, and in the real-time one-process sim a single period's noise
alone costs it an NMSE of 0.03-0.07 (what the fake's own model scores), depending on the machine's load.
Three held-out periods keep the held-out NMSE from measuring one period's noise, five fitted ones halve the
parameters' variance against two. With the paper's 0.1 Hz fundamental that is an 80 s run; a period whose
recording stalled is dropped, so the margin also absorbs a busy machine."""
HELD_OUT = 3
"""Whole periods held out for the NMSE."""


def excitation_condition(arm: ArmDynamics, base: BaseParameters, traj: FourierExcitation, samples: int = 60) -> float:
    """cond(W) of Eq. 37 for ``traj`` sampled over one period."""
    t = np.linspace(0, traj.period, samples)
    return float(np.linalg.cond(base.reduce(stacked_regressor(arm, *traj.sample(t)))))


def design_excitation(arm: ArmDynamics, base: BaseParameters, q_init: NDArray, velocity_limit: NDArray,
                      seed: int = 0, candidates: int = 40, progress: Callable[[str], None] | None = None
                      ) -> tuple[FourierExcitation, float]:
    """The optimised excitation from ``q_init`` within ``RANGE``, half ``velocity_limit`` and ``ACCELERATION``."""
    return optimise_excitation(lambda tr: excitation_condition(arm, base, tr), arm.n, q_init, RANGE,
                               0.5 * np.asarray(velocity_limit), ACCELERATION, seed=seed, candidates=candidates,
                               progress=progress)
