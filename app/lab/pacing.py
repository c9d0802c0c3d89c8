"""Real-time pacing of a live run against the wall clock, and the real-time factor it achieves.

Simulated time is anchored to the wall clock: at speed s the run should have reached
t_target = t_anchor + s (wall - wall_anchor). The worker computes the samples that are due (at
most one chunk's worth, so that it looks at its inbox often) and sleeps when it is ahead. When
the loop cannot keep up (t_target - t > MAX_LAG_WALL s), it does not try to catch up in a
burst: it re-anchors at the present (the run goes slower than asked, and says so through the
achieved real-time factor). As in MuJoCo's Python viewer.
"""

from __future__ import annotations

from collections import deque

#: Speeds of the speed control: real-time factors to hold; None = as fast as possible.
SPEEDS: dict[str, float | None] = {
    "0.1x": 0.1,
    "0.25x": 0.25,
    "0.5x": 0.5,
    "1x": 1.0,
    "as fast as possible": None,
}
DEFAULT_SPEED = "1x"

#: Largest lag of simulated behind wall time [s of wall time] before the pacer re-anchors.
#: Not 0.1 s: a worker thread that waits that long for a core or for the interpreter's lock
#: (one process's 15 sessions' workers and publishers, on a shared machine) is not a loop
#: that cannot keep up, and giving up each such backlog lost the run's real time for good
#: (15 mixed sessions in one process, load average 17: 106 to 176 re-anchors in 8 s and a
#: median real-time factor of 0.85-0.92 at 0.1 s; 2-5 and 1.00 at 1 s; docs/deployment.md,
#: "Lab processes"). A backlog is caught up in chunks of CHUNK_WALL_BUDGET, the inbox read
#: between them; a loop really slower than asked still re-anchors, once a second.
MAX_LAG_WALL = 1.0
#: Longest stretch of computing [s] before the worker looks at its inbox again.
CHUNK_WALL_BUDGET = 1.0 / 60.0
#: Longest sleep [s] while ahead of the wall clock (the worker wakes early for any message).
MAX_SLEEP = 1.0 / 30.0
#: Time window [s of wall time] of the achieved real-time factor.
RATE_WINDOW = 1.0
#: Least wall time [s] of samples computed per call when on time: each advance() call has a fixed
#: cost of about 0.1 ms (benchmarks/live.py), so at T = 0.1 ms waking for every sample or two
#: spent 5x the loop's own CPU; and each wake of a worker is a turn at the interpreter's lock,
#: which a process's 15 sessions share with their display and viser's event loop (at 4 ms, an
#: exp preset at T = 10 ms woke its worker for every sample: 1500 wakes a second per process,
#: its workers 30 % of a core). One display frame (1/30 s): nothing shown waits for it, and a
#: student's change still wakes the worker at once (the inbox), applied at the run's present.
MIN_BATCH_WALL = 1.0 / 30.0


class Pacer:
    """Decides how many samples are due now, from the wall clock and the simulated time."""

    def __init__(self, speed: float | None = 1.0) -> None:
        self.speed = speed
        self.resyncs = 0
        self._wall0 = 0.0
        self._sim0 = 0.0

    def anchor(self, wall: float, sim_t: float) -> None:
        """From now on, sim_t corresponds to the wall time `wall`."""
        self._wall0, self._sim0 = wall, sim_t

    def set_speed(self, speed: float | None, wall: float, sim_t: float) -> None:
        self.speed = speed
        self.anchor(wall, sim_t)

    def plan(self, wall: float, sim_t: float, T: float, cost: float) -> tuple[int, float]:
        """(samples to compute now, wall seconds to sleep first if none are due).

        cost: the recent wall time of one sample [s], which bounds the chunk to
        CHUNK_WALL_BUDGET.
        """
        chunk = max(1, int(CHUNK_WALL_BUDGET / cost)) if cost > 0.0 else 1
        if self.speed is None:
            return chunk, 0.0
        target = self._sim0 + (wall - self._wall0) * self.speed
        behind = target - sim_t  # [s of simulated time]
        if behind > MAX_LAG_WALL * self.speed:
            self.resyncs += 1
            self.anchor(wall, sim_t)  # give up the backlog: slower than asked, never a burst
            return chunk, 0.0
        due = max(T, MIN_BATCH_WALL * self.speed)  # [s of simulated time] worth a call
        if behind >= due * (1.0 - 1e-9):
            return min(chunk, max(1, int(behind / T + 1e-9))), 0.0
        return 0, min(MAX_SLEEP, (due - behind) / self.speed)


class RateMeter:
    """Simulated seconds per wall second over the last RATE_WINDOW seconds."""

    def __init__(self, window: float = RATE_WINDOW) -> None:
        self.window = window
        self._points: deque[tuple[float, float]] = deque()

    def clear(self) -> None:
        self._points.clear()

    def add(self, wall: float, sim_t: float) -> None:
        self._points.append((wall, sim_t))
        while len(self._points) > 2 and wall - self._points[1][0] > self.window:
            self._points.popleft()

    def rate(self) -> float | None:
        if len(self._points) < 2:
            return None
        (w0, s0), (w1, s1) = self._points[0], self._points[-1]
        return (s1 - s0) / (w1 - w0) if w1 > w0 else None
