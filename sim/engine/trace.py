"""What a run records: one row per control sample (Recorder), events, and the Trace.

The engine's kernel writes each sample as one row of a block in the OUT layout below (derived
from the column names, not typed in); Recorder.append copies a block into its arrays.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

Vector = NDArray[np.float64]

#: Columns of trace.csv, one row per control sample (see Trace.columns for units).
SCALAR_COLUMNS = ("t", "lambda", "lambda_d", "phi", "orient_err", "delta_F", "cond_J", "eta")
VECTOR_COLUMNS: dict[str, tuple[str, ...]] = {
    "p": ("px", "py", "pz"),
    "pd": ("pdx", "pdy", "pdz"),
    "dx": tuple(f"dx{i}" for i in range(1, 7)),  # Delta x, eq. (12)
    "z": tuple(f"z{i}" for i in range(1, 7)),  # eq. (13)
    "dxdot": tuple(f"dxdot{i}" for i in range(1, 7)),  # Delta x dot (true velocities)
    "zdot": tuple(f"zdot{i}" for i in range(1, 7)),  # z dot (true minus estimated velocity)
    "V": tuple(f"V{i}" for i in range(1, 7)),
    "q": tuple(f"q{i}" for i in range(1, 7)),
    "f_f": ("ffx", "ffy", "ffz"),
    "dR": tuple(f"dR{i}{j}" for i in range(1, 4) for j in range(1, 4)),  # dR_n = R_d^T R_n
    "Rn": tuple(f"Rn{i}{j}" for i in range(1, 4) for j in range(1, 4)),
    "Rd": tuple(f"Rd{i}{j}" for i in range(1, 4) for j in range(1, 4)),
    # the sliding-mode variables of Section 3, per axis i = 1..6 of x = [p; phi_o]: s, s_d
    # and s1 in m/s (axes 1-3) and rad/s (axes 4-6); sigma, K_beta s1 + sign(s1) integrated,
    # in s. The values sample k computes (sigma before its update, as eq. 29 uses it); NaN for
    # the model-based baseline, which has no sliding variable. (x_bar = xhat - x_a of eq. 14
    # is dx - z, and its rate dxdot - zdot: not recorded twice.)
    "s": tuple(f"s_{i}" for i in range(1, 7)),  # s, eq. (16)
    "s_d": tuple(f"sd_{i}" for i in range(1, 7)),  # s_d = s(0) exp(-k1 t), eq. (30)
    "s1": tuple(f"s1_{i}" for i in range(1, 7)),  # s1 = s - s_d, eq. (32)
    "sigma": tuple(f"sigma_{i}" for i in range(1, 7)),  # eq. (31) [s]
}
#: Columns added after traces were first stored (21 Dec 2026, the sliding-mode views): a trace,
#: bundle or stored run without them is read with them NaN (`complete_columns`).
ADDED_COLUMNS = ("s", "s_d", "s1", "sigma")


def _layout() -> dict[str, tuple[int, int]]:
    out: dict[str, tuple[int, int]] = {}
    c = 0
    for name in SCALAR_COLUMNS:
        out[name] = (c, 1)
        c += 1
    for key, names in VECTOR_COLUMNS.items():
        out[key] = (c, len(names))
        c += len(names)
    return out


#: Where each recorded quantity sits in a row of the kernel's output block: (first, width).
OUT = _layout()
OUT_WIDTH = sum(w for _, w in OUT.values())
# the same, as constants the kernel reads (numba freezes module globals at compile time)
O_T, O_LAMBDA, O_LAMBDA_D, O_PHI = OUT["t"][0], OUT["lambda"][0], OUT["lambda_d"][0], OUT["phi"][0]
O_ORIENT, O_DELTA_F, O_COND, O_ETA = (
    OUT["orient_err"][0], OUT["delta_F"][0], OUT["cond_J"][0], OUT["eta"][0],
)  # fmt: skip
O_P, O_PD, O_DX, O_Z, O_DXDOT = (
    OUT["p"][0],
    OUT["pd"][0],
    OUT["dx"][0],
    OUT["z"][0],
    OUT["dxdot"][0],
)
O_ZDOT, O_V, O_Q, O_FF = OUT["zdot"][0], OUT["V"][0], OUT["q"][0], OUT["f_f"][0]
O_DR, O_RN, O_RD = OUT["dR"][0], OUT["Rn"][0], OUT["Rd"][0]
O_S, O_SD, O_S1, O_SIGMA = OUT["s"][0], OUT["s_d"][0], OUT["s1"][0], OUT["sigma"][0]


def complete_columns(data: dict[str, Any]) -> dict[str, Any]:
    """`data` (arrays by SCALAR_COLUMNS / VECTOR_COLUMNS key, one row per sample) with every
    column of ADDED_COLUMNS it lacks filled with NaN: a trace recorded before they existed."""
    n = len(data["t"])
    out = dict(data)
    for key in ADDED_COLUMNS:
        if key not in out:
            out[key] = np.full((n, len(VECTOR_COLUMNS[key])), np.nan)
    return out


#: Every kind of event a run records, by who records it. Event refuses any other kind, and the
#: import schema (app.runs.import_schema) reads this set: what a run can log, a bundle can carry.
EVENT_KINDS = frozenset(
    {
        # the engine (sim.engine.loop, sim.engine.plant, sim.engine.runner)
        "lift_off", "touch_down", "diverged",
        # a live run's set-up at t = 0 (app.lab.live): loaded, reset, or restarted by a change
        "load", "reset", "gain_set", "controller", "sampling_time", "surface", "settings",
        # a live run's changes at the next sample (app.lab.live)
        "gains", "plant", "surface_model",
        # a live run that goes on from a lecture's shared run (app.lab.live.LiveRun.branched)
        "branch",
        # a schedule's event in force from this sample (sim.spec.Scheduled; live and headless)
        "schedule",
        # the session's marks (app.lab.worker; sim.spec.TIMELINE_MARKS)
        "play", "pause", "finished", "failed",
    }
)  # fmt: skip


@dataclass(frozen=True)
class Event:
    """Something that happened at a sample: a gain change, a friction step, a lift-off, ...

    kind is one of EVENT_KINDS (ValueError otherwise)."""

    t: float
    kind: str
    detail: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.kind not in EVENT_KINDS:
            raise ValueError(
                f"event kind {self.kind!r} is not one of EVENT_KINDS: "
                + ", ".join(sorted(EVENT_KINDS))
            )


@dataclass
class Trace:
    """A recorded run: arrays of one row per control sample, plus events and settings."""

    preset: str
    controller: str
    T: float
    data: dict[str, Vector]
    events: list[Event]
    settings: dict[str, Any]
    wall_time: float = 0.0
    status: str = "finished"  # or "diverged"

    def __len__(self) -> int:
        return len(self.data["t"])

    @property
    def t(self) -> Vector:
        return self.data["t"]

    def column(self, name: str) -> Vector:
        for key, names in VECTOR_COLUMNS.items():
            if name in names:
                return self.data[key][:, names.index(name)]
        return self.data[name]

    def header(self) -> list[str]:
        cols = list(SCALAR_COLUMNS)
        for names in VECTOR_COLUMNS.values():
            cols.extend(names)
        return cols

    def to_csv(self, path: Path | str) -> None:
        """Write one row per sample with the columns of `header()`."""
        n = len(self)
        blocks = [self.data[c].reshape(n, 1) for c in SCALAR_COLUMNS]
        blocks += [self.data[k].reshape(n, -1) for k in VECTOR_COLUMNS]
        table = np.hstack(blocks)
        # each value as f"{v:.10g}", the rows as csv.writer ends them, in one % per row (half
        # the time of csv.writer's row of f-strings, the same bytes)
        row = ",".join(["%.10g"] * table.shape[1]) + "\r\n"
        with open(path, "w", newline="") as fh:
            csv.writer(fh).writerow(self.header())
            fh.writelines(row % tuple(values) for values in table.tolist())


class Recorder:
    """Preallocated rows for n samples in the OUT layout (the engine writes them in place).

    `table` holds one row per sample; `data` gives each column (or group of columns) of
    SCALAR_COLUMNS / VECTOR_COLUMNS as a view into it; `trimmed()` copies the recorded rows.
    """

    def __init__(self, n: int) -> None:
        self.k = 0
        self._set_table(np.full((max(int(n), 0), OUT_WIDTH), np.nan))

    def _set_table(self, table: Vector) -> None:
        self.table = table
        self.n = table.shape[0]
        self.data: dict[str, Vector] = {}
        for name, (c, width) in OUT.items():
            self.data[name] = table[:, c] if name in SCALAR_COLUMNS else table[:, c : c + width]

    def grow(self, n: int) -> None:
        """Room for n samples (the recorded ones kept)."""
        bigger = np.full((n, OUT_WIDTH), np.nan)
        bigger[: self.k] = self.table[: self.k]
        self._set_table(bigger)

    def _grow(self, n: int) -> None:
        self.grow(n)

    def reserve(self, rows: int) -> Vector:
        """The next `rows` rows of the table (grown when full), for the engine to write into."""
        if self.k + rows > self.n:
            self.grow(max(2 * self.n, self.k + rows, 1024))
        return self.table[self.k : self.k + rows]

    def append(self, O: Vector, rows: int) -> None:
        """Copy the first `rows` rows of a block in the OUT layout."""
        self.reserve(rows)[:] = O[:rows]
        self.k += rows

    def trimmed(self) -> dict[str, Vector]:
        return {key: np.ascontiguousarray(arr[: self.k]) for key, arr in self.data.items()}
