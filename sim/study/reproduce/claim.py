"""A claim of the paper, and how the lab judges it on the runs of one column.

A claim is a sentence of the paper (quoted verbatim with its section; inline formulas are
written as plain text, e.g. "x- and z-axes" for "$x$- and $z$-axes"), the lab's reading of it
(a tolerance the lab chooses, written next to the paper's number), the runs it reads, and a
small function that measures those runs and says whether the reading is met:

    @claim("S4-1", "4.1", "Fig. 4", runs=("exp1", "exp2"),
           paper="As can be appreciated in both cases, they are under 2 mm ...",
           reading="90th percentile of |dx1| and |dx3| <= 2 mm, both runs")
    def position_under_2_mm(runs: ColumnRuns) -> Measured:
        ...
        return Measured(ok, "exp1 x 0.342 mm, ...", values, why_ok="...", why_not="...")

`Claim.judge(runs)` turns that into a verdict, by rules that are the same for every claim:

1. a run the claim reads was not run in this column (its settings do not exist there):
   NOT_RUN, and the reason the plan gave;
2. a run is shorter than the time the claim needs (the quick reproduction shortens every run):
   NOT_EVALUATED;
3. a run the claim needs to finish diverged: DIFFERS. A divergence is a result: the claim is
   measured on the samples before it (sim.study.measure.healthy) and the reason says when and
   why each run stopped and whether those samples alone would have met the reading;
4. otherwise HOLDS when the measurement meets the reading, else DIFFERS with the measured
   number.

Nothing here knows a number of the paper: those are in the claim functions (sections 4 and 5,
baselines, sampling).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from sim.study.measure import (
    Vector,
    divergence_reason,
    divergence_time,
    duration_of,
    listing,
    number_text,
    p90_of,
    ratio,
)

if TYPE_CHECKING:  # pragma: no cover
    from sim.engine.runner import Trace

HOLDS, DIFFERS, NOT_EVALUATED, NOT_RUN = "holds", "differs", "not evaluated", "not run"
VERDICTS = (HOLDS, DIFFERS, NOT_EVALUATED, NOT_RUN)


@dataclass(frozen=True)
class ColumnRuns(Mapping[str, "Trace"]):
    """The traces of one column of the table by run name ("exp1", "sec5", ...), and why the runs
    the plan could not make in this column are missing (`skipped`)."""

    column: str
    traces: Mapping[str, Trace]
    skipped: Mapping[str, str] = field(default_factory=dict)
    quick: bool = False

    def __getitem__(self, name: str) -> Trace:
        return self.traces[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self.traces)

    def __len__(self) -> int:
        return len(self.traces)


@dataclass(frozen=True)
class Measured:
    """What a claim function measured: whether the reading is met, the numbers as text (with
    units) and as values (SI units), and the reason for either verdict."""

    ok: bool
    text: str
    values: Mapping[str, float] = field(default_factory=dict)
    why_ok: str = ""
    why_not: str = ""


@dataclass(frozen=True)
class ClaimResult:
    """One cell of the reproduction table: a claim judged on one column's runs."""

    id: str  # the claim's id, e.g. "S4-1"
    column: str  # the column's key, e.g. "printed/paper"
    verdict: str  # one of VERDICTS
    measured: str  # what the lab measures (numbers with units)
    why: str  # the reason for the verdict
    values: Mapping[str, float] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        return {
            "id": self.id,
            "column": self.column,
            "verdict": self.verdict,
            "measured": self.measured,
            "why": self.why,
            "values": dict(self.values),
        }


Measure = Callable[[ColumnRuns], Measured]


@dataclass(frozen=True)
class Claim:
    """A claim of the paper with the lab's reading of it (see the module's doc)."""

    id: str  # "S4-1": the section, then the order in which the paper makes its claims
    section: str  # where the sentence stands, e.g. "4.1"
    figure: str  # the figure the sentence is about, e.g. "Fig. 4"
    paper: str  # the paper's sentence, verbatim
    reading: str  # the lab's reading of it: what is measured and the tolerance
    runs: tuple[str, ...]  # the run names it reads
    measure: Measure = field(repr=False)
    must_finish: tuple[str, ...] | None = None  # runs whose divergence makes it differ (all)
    until: float = 0.0  # [s] the runs must have been asked for at least this long

    @property
    def name(self) -> str:
        """The claim function's name, e.g. position_under_2_mm."""
        return getattr(self.measure, "__name__", self.id)

    def judge(self, runs: ColumnRuns) -> ClaimResult:
        """The verdict of this claim on one column's runs (rules 1-4 of the module's doc)."""
        missing = [n for n in self.runs if n not in runs]
        if missing:
            why = "; ".join(f"{n}: {runs.skipped.get(n, 'not in the plan')}" for n in missing)
            return ClaimResult(self.id, runs.column, NOT_RUN, "", why)
        short = [n for n in self.runs if duration_of(runs[n]) < self.until - 1e-9]
        if short:
            why = (
                f"the quick runs ({', '.join(short)}) end before t = {self.until:g} s, "
                "which this claim needs"
            )
            return ClaimResult(self.id, runs.column, NOT_EVALUATED, "", why)
        m = self.measure(runs)
        must = self.runs if self.must_finish is None else self.must_finish
        stopped = [n for n in must if divergence_time(runs[n]) is not None]
        if stopped:
            parts = [
                f"{n} diverged at t = {divergence_time(runs[n]):.2f} s "
                f"({divergence_reason(runs[n])})"
                for n in stopped
            ]
            why = "; ".join(parts) + " (measured on the samples before the divergence)"
            why += "; those samples alone would meet the reading" if m.ok else f"; {m.why_not}"
            return ClaimResult(self.id, runs.column, DIFFERS, m.text, why, m.values)
        if m.ok:
            return ClaimResult(self.id, runs.column, HOLDS, m.text, m.why_ok, m.values)
        return ClaimResult(self.id, runs.column, DIFFERS, m.text, m.why_not, m.values)


def claim(
    id: str,
    section: str,
    figure: str,
    *,
    paper: str,
    reading: str,
    runs: tuple[str, ...],
    must_finish: tuple[str, ...] | None = None,
    until: float = 0.0,
) -> Callable[[Measure], Claim]:
    """Decorator: a measuring function becomes the Claim of these words."""

    def make(fn: Measure) -> Claim:
        return Claim(id, section, figure, paper, reading, runs, fn, must_finish, until)

    return make


# --- the shapes the claim functions share -------------------------------------------------------
def all_within(
    values: Mapping[str, float],
    bound: float,
    text: Callable[[float], str],
    why_ok: str,
    why_not: str,
) -> Measured:
    """Every run's value at most `bound` ("under 2 mm, both runs"), each written with `text`."""
    ok = all(v <= bound for v in values.values())
    return Measured(ok, listing(values, text), dict(values), why_ok, why_not)


def compared(
    runs: ColumnRuns,
    a: str,
    b: str,
    error: Callable[[Trace], Vector],
    text: Callable[[float], str],
) -> tuple[dict[str, float], str]:
    """p90 of error over the healthy samples of runs a and b and their ratio a / b: the values
    {a, b, "ratio"} and "a 0.5 mm, b 0.4 mm, ratio 1.25"."""
    va, vb = p90_of(runs[a], error), p90_of(runs[b], error)
    r = ratio(va, vb)
    return {a: va, b: vb, "ratio": r}, f"{listing({a: va, b: vb}, text)}, ratio {number_text(r)}"


__all__ = [
    "DIFFERS",
    "HOLDS",
    "NOT_EVALUATED",
    "NOT_RUN",
    "VERDICTS",
    "Claim",
    "ClaimResult",
    "ColumnRuns",
    "Measured",
    "all_within",
    "claim",
    "compared",
]
