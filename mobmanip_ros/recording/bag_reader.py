"""Read sensor_msgs/JointState back from a bag folder (complete, or killed: the surviving chunks)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from mobmanip_ros.recording.recover import RecoveryError, read_mcap


class BagContentError(ValueError):
    """The bag lacks what is asked for; the message names it."""


def read_joint_states(folder: str | Path, topic: str, names: tuple[str, ...]
                      ) -> tuple[NDArray, NDArray, NDArray]:
    """(stamps s, positions, efforts) of ``names`` from ``topic``, in time order."""
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import JointState

    folder = Path(folder)
    files = sorted(folder.glob("*.mcap"))
    if not files:
        raise BagContentError(f"{folder}: no .mcap files")
    rows = []
    without_effort = 0
    topics_seen: set[str] = set()
    for path in files:
        try:
            contents = read_mcap(path)
        except RecoveryError as exc:
            raise BagContentError(str(exc)) from exc
        topics_seen |= {c.topic for c in contents.channels.values()}
        ids = {i for i, c in contents.channels.items() if c.topic == topic}
        for m in contents.messages:
            if m.channel_id not in ids:
                continue
            msg = deserialize_message(m.data, JointState)
            index = {n: i for i, n in enumerate(msg.name)}
            if not all(n in index for n in names):
                raise BagContentError(f"{topic} lacks joints {[n for n in names if n not in index]}")
            if len(msg.effort) != len(msg.name):
                without_effort += 1          # before the drives' first current frames
                continue
            rows.append((msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec,
                         [msg.position[index[n]] for n in names], [msg.effort[index[n]] for n in names]))
    if not rows and not without_effort:
        raise BagContentError(f"{folder}: no {topic} messages (topics in the bag: {sorted(topics_seen)})")
    if without_effort > len(rows):
        raise BagContentError(f"{topic}: {without_effort} of {without_effort + len(rows)} messages carry no effort "
                              "(torque); identification needs efforts")
    rows.sort(key=lambda r: r[0])
    return np.array([r[0] for r in rows]), np.array([r[1] for r in rows]), np.array([r[2] for r in rows])


def resample_uniform(stamps: NDArray, *signals: NDArray) -> tuple[NDArray, ...]:
    """Linear interpolation of ``signals`` (rows per stamp) onto a uniform grid at the median step."""
    keep = np.concatenate([[True], np.diff(stamps) > 0])
    stamps = stamps[keep]
    dt = float(np.median(np.diff(stamps)))
    grid = np.arange(stamps[0], stamps[-1], dt)
    return (grid,) + tuple(np.column_stack([np.interp(grid, stamps, s[keep][:, j]) for j in range(s.shape[1])])
                           for s in signals)
