"""``ros2 run mobmanip_ros mobmanip_export_urdf [-c robot.yaml] [-o robot.urdf]``: write the robot's URDF."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from mobmanip_ros.core.errors import ConfigError
from mobmanip_ros.core.robot_config import load_robot_config
from mobmanip_ros.core.urdf import robot_urdf
from mobmanip_ros.resources import config_file


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("-c", "--config", type=Path, default=None, help="robot description (default: the package's)")
    parser.add_argument("-o", "--output", type=Path, default=None, help="output file (default: standard output)")
    args = parser.parse_args(argv)
    try:
        cfg = load_robot_config(args.config or config_file("robot.yaml"))
    except (ConfigError, FileNotFoundError) as exc:
        print(f"export_urdf: {exc}", file=sys.stderr)
        return 2
    text = robot_urdf(cfg)
    if args.output is None:
        sys.stdout.write(text)
    else:
        args.output.write_text(text)
        print(f"wrote {args.output}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
