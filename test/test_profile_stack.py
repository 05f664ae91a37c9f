"""tools/profile_stack: py-spy's collapsed stacks read back into self and inclusive shares, by hand-counted cases."""
from __future__ import annotations

from pathlib import Path

from mobmanip_ros.tools.profile_stack import collapsed, shares


def test_shares_count_the_top_frame_as_self_and_every_frame_once_as_inclusive(tmp_path: Path) -> None:
    raw = tmp_path / "raw.txt"
    raw.write_text("main (a.py:1);cycle (loop.py:10);law (law.py:5) 6\n"
                   "main (a.py:1);cycle (loop.py:10) 2\n"
                   "main (a.py:1);recurse (r.py:3);recurse (r.py:3) 2\n")
    stacks = collapsed(raw)
    assert [count for _, count in stacks] == [6, 2, 2]
    own, inclusive = shares(stacks, top=10)
    assert dict(own) == {"law law.py:5": 0.6, "cycle loop.py:10": 0.2, "recurse r.py:3": 0.2}
    # A frame twice on one stack (recursion) counts once; main is on every stack.
    assert dict(inclusive) == {"main a.py:1": 1.0, "cycle loop.py:10": 0.8, "law law.py:5": 0.6,
                               "recurse r.py:3": 0.2}
