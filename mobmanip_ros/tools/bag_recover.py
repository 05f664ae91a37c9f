"""``ros2 run mobmanip_ros bag_recover <bag folder> [-o out]``: rebuild a bag whose recorder was killed."""
from __future__ import annotations

import argparse
import sys

from mobmanip_ros.recording.recover import recover_bag


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("folder")
    parser.add_argument("-o", "--output", default=None, help="output folder (default: <folder>_recovered)")
    args = parser.parse_args(argv)
    out = recover_bag(args.folder, args.output)
    print(f"recovered into {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
