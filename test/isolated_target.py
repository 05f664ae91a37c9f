"""An object for test_isolated to serve from a child process (importable there through PYTHONPATH)."""
from __future__ import annotations

import os
import time
from pathlib import Path


class Target:
    def __init__(self, marker: str, emit) -> None:
        self.marker, self.emit, self.value = Path(marker), emit, 0

    def add(self, a: int, b: int) -> int:
        return a + b

    def refuse(self, why: str) -> None:
        raise ValueError(why)

    def store(self, value: int) -> None:
        self.value = value

    def stored(self) -> int:
        return self.value

    def shout(self, count: int) -> None:
        for i in range(count):
            self.emit("number", i)

    def slow(self, seconds: float) -> str:
        self.emit("slow started")
        time.sleep(seconds)
        self.emit("slow done")
        return "done"

    def arm(self) -> None:
        self.armed = True

    def is_armed(self) -> bool:
        return getattr(self, "armed", False)

    def pid(self) -> int:
        return os.getpid()

    def die(self) -> None:
        os._exit(3)

    def close(self) -> None:
        self.marker.write_text("closed")
