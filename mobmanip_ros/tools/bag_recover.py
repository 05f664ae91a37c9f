"""``ros2 run mobmanip_ros mobmanip_bag_recover <bag folder> [-o out]``: rebuild a bag whose recorder was killed.

Keeps every chunk that decodes; damaged chunks are skipped and listed. Exit code 0: everything that
reached the disk was recovered; 1: recovered, but damaged chunks or records were skipped; 2: nothing
written (no such folder, no .mcap files, a file that is not MCAP, or the output exists).
"""
from __future__ import annotations

import argparse
import sys

from mobmanip_ros.recording.bag_writer import RecordingError
from mobmanip_ros.recording.recover import RecoveryError, recover_bag


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("folder")
    parser.add_argument("-o", "--output", default=None,
                        help="new output folder (default: <folder>_recovered); never overwritten")
    args = parser.parse_args(argv)
    try:
        recovery = recover_bag(args.folder, args.output)
    except (RecoveryError, RecordingError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    for name, size in recovery.incomplete_tails.items():
        print(f"{name}: dropped its incomplete last record ({size} bytes, being written when the recorder stopped)")
    for damage in recovery.damage:
        print(f"warning: skipped {damage}", file=sys.stderr)
    if recovery.orphaned:
        print(f"warning: dropped {recovery.orphaned} messages whose channel was defined only in a skipped chunk",
              file=sys.stderr)
    print(f"recovered {recovery.messages} messages into {recovery.output} (chunks: {recovery.chunks} decoded, "
          f"{len(recovery.damage)} damaged parts skipped; .mcap files: {recovery.files})")
    return 1 if recovery.lost_data else 0


if __name__ == "__main__":
    sys.exit(main())
