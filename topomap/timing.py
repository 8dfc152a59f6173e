"""Wall-clock and CPU seconds of consecutive stages, and the process's peak memory."""

from __future__ import annotations

import resource
import sys
import time

__all__ = ["StageTimer", "peak_rss_bytes"]


class StageTimer:
    """Times consecutive stages: each :meth:`lap` closes the stage running since the last one.

    Attributes
    ----------
    wall, cpu : dict of str -> float
        Seconds per stage name, in the order the stages ran (a repeated name adds up). CPU
        seconds are the process's (every thread), so they may exceed the wall time.

    Examples
    --------
    >>> t = StageTimer()
    >>> _ = sum(range(10_000)); t.lap("sum")
    >>> list(t.wall), t.wall["sum"] >= 0.0, t.cpu["sum"] >= 0.0
    (['sum'], True, True)
    """

    def __init__(self) -> None:
        self.wall: dict[str, float] = {}
        self.cpu: dict[str, float] = {}
        self._wall = time.perf_counter()
        self._cpu = time.process_time()

    def restart(self) -> None:
        """Start the next stage now, the time since the last lap not counted (timed apart)."""
        self._wall, self._cpu = time.perf_counter(), time.process_time()

    def lap(self, name: str) -> None:
        wall, cpu = time.perf_counter(), time.process_time()
        self.wall[name] = self.wall.get(name, 0.0) + wall - self._wall
        self.cpu[name] = self.cpu.get(name, 0.0) + cpu - self._cpu
        self._wall, self._cpu = wall, cpu


def peak_rss_bytes() -> int:
    """The peak resident set size of this process so far, in bytes.

    Examples
    --------
    >>> peak_rss_bytes() > 0
    True
    """
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return int(peak) if sys.platform == "darwin" else int(peak) * 1024  # Linux: KiB
