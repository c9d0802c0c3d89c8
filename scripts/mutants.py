"""Mutation harness: does the suite guard the physics of the one engine?

    .venv/bin/python scripts/mutants.py                 # every mutation, writes docs/mutations.md
    .venv/bin/python scripts/mutants.py --only a d      # some of them
    .venv/bin/python scripts/mutants.py --out /tmp/m.md # the table elsewhere

Each mutation is a slip a student (or an engineer) could make in the engine's source: one or
more exact substitutions (file, old text, new text). For each, the repository's sim/, tests/,
lessons/, assets/ and pyproject.toml are copied to a temporary directory, the substitution is
made there (never in the working tree) and the mutation's tests run on the copy, with the
copy's own numba cache (NUMBA_CACHE_DIR inside the copy: sim.model.kernel would otherwise
share the working tree's .numba_cache). A mutation is caught when at least one of its tests
fails. A substitution whose old text is not found exactly once is refused (MutationError):
the harness cannot silently test an unmutated engine. Before any mutation, the union of all
the tests runs on an unmutated copy and must pass (the baseline): a test that fails anyway
catches nothing.

The tests named for each mutation compare the engine with an independent reference: the
paper's equations transcribed in tests/control_oracle.py, pinocchio, closed forms and
analytic solutions written out in the tests (never the engine with itself, never a lesson's
threshold).
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: What a copy holds: enough for the tests of sim (the app is not needed by them).
COPIED = ("sim", "tests", "lessons", "assets", "pyproject.toml")
IGNORED = shutil.ignore_patterns("__pycache__", ".numba_cache", ".pytest_cache", "*.pyc")
#: A mutation whose tests run longer than this is recorded as a timeout (not as caught).
TIMEOUT = 1800.0  # [s]


class MutationError(Exception):
    """A substitution cannot be made exactly once: the mutation would test nothing."""

    def __init__(self, file: str, old: str, count: int) -> None:
        self.file, self.old, self.count = file, old, count
        super().__init__(f"{file}: the old text {old!r} occurs {count} times, not exactly once")


class HarnessError(Exception):
    """The harness itself cannot run as stated (baseline failing, tests not found, ...)."""


@dataclass(frozen=True)
class Edit:
    """One exact substitution in a file of the repository (path relative to its root)."""

    file: str
    old: str
    new: str


@dataclass(frozen=True)
class Mutation:
    key: str
    slip: str  # what changed, in words
    equation: str  # the paper's equation (or the model) it breaks
    edits: tuple[Edit, ...]
    tests: tuple[str, ...]  # pytest node ids (relative to the repository's root)


OBS = "sim/control/observer.py"
FRI = "sim/model/friction.py"
PLA = "sim/engine/plant.py"
T_ORACLE = "tests/test_observer.py::test_kernel_agrees_with_the_numpy_transcription_of_eqs_12_to_45"
T_EQ44 = "tests/test_observer.py::test_the_orientation_law_of_eq_44_at_one_sample"
T_EQ45 = "tests/test_closed_loop.py::test_an_initial_orientation_error_decays_as_eq_45_predicts"
T_DAMPING = "tests/test_friction.py::test_lugre_force_off_steady_state_has_the_bristle_damping"
T_LUGRE_RATE = "tests/test_plant.py::test_lugre_bristle_state_follows_its_ode_in_the_plant"
T_EQ52 = "tests/test_dynamics.py::test_constrained_acceleration_and_lambda_of_eq_52"
T_LUGRE_EQ54 = "tests/test_plant.py::test_lugre_sliding_start_keeps_the_constraint"
T_POWER = "tests/test_plant.py::test_friction_dissipates_its_power"
T_ENERGY = "tests/test_plant.py::test_frictionless_slide_conserves_energy"
T_SUMS = "tests/test_controller.py::test_discrete_integrals_are_explicit_sums"
T_SIGN31 = "tests/test_controller.py::test_zero_error_start_and_sign_term"

MUTATIONS: tuple[Mutation, ...] = (
    Mutation(
        "a", "sign(s1) with the wrong sign", "eq. (31)",
        (Edit(OBS, "g.k_beta[i] * W.s1[i] + np.sign(W.s1[i])",
              "g.k_beta[i] * W.s1[i] - np.sign(W.s1[i])"),),
        (T_ORACLE,),
    ),
    Mutation(
        "b", "Q_x dropped from the observer's integral", "eq. (23)",
        (Edit(OBS, "x_hat[i] = W.t1[i] + W.t2[i]", "x_hat[i] = st.int_xhat_dot[i] + W.t2[i]"),),
        (T_ORACLE,),
    ),
    Mutation(
        "c", "Lambda_x in place of Lambda_z", "eq. (24)",
        (Edit(OBS, "kd * Lz[i] * st.int_z[i] + Lz[i] * z[i]",
              "kd * Lx[i] * st.int_z[i] + Lx[i] * z[i]"),),
        (T_ORACLE,),
    ),
    Mutation(
        "d", "k_eps doubled", "eq. (44)",
        (Edit(OBS, "D[r, D_OMEGA + a] - g.k_eps * W.Reps[a]",
              "D[r, D_OMEGA + a] - 2.0 * g.k_eps * W.Reps[a]"),),
        (T_ORACLE, T_EQ44),
    ),
    Mutation(
        "e", "xi1 and xi2 swapped", "eqs. (16), (40)",
        (Edit(OBS, "W.s_f[i] = pinv[i] * (g.xi2 * dF)", "W.s_f[i] = pinv[i] * (g.xi1 * dF)"),
         Edit(OBS, "fscale = lam_d - g.xi1 * dF", "fscale = lam_d - g.xi2 * dF")),
        (T_ORACLE,),
    ),
    Mutation(
        "f", "LuGre's sigma1 damping term dropped", "ref. [8] (LuGre)",
        (Edit(FRI, "s1 = g.sigma1 * math.exp(-(x * x))", "s1 = 0.0"),),
        (T_DAMPING, T_LUGRE_RATE),
    ),
    Mutation(
        "g", "k_eps doubled, seen in closed loop only", "eq. (45)",
        (Edit(OBS, "D[r, D_OMEGA + a] - g.k_eps * W.Reps[a]",
              "D[r, D_OMEGA + a] - 2.0 * g.k_eps * W.Reps[a]"),),
        (T_EQ45,),
    ),
    # --- further plausible slips ------------------------------------------------------------
    Mutation(
        "h", "Baumgarte's beta phi term with the wrong sign", "eqs. (52), (54)",
        (Edit(PLA, "free = Ax0 + Adot + P.alpha * phi_dot + P.beta * phi",
              "free = Ax0 + Adot + P.alpha * phi_dot - P.beta * phi"),),
        (T_EQ52, T_LUGRE_EQ54),
    ),
    Mutation(
        "i", "contact friction pushing along the velocity", "Appendix B, -J^T f_f",
        (Edit(PLA, "B.r0[i] = ti - (J[0, i] * a[0] + J[1, i] * a[1] + J[2, i] * a[2])",
              "B.r0[i] = ti + (J[0, i] * a[0] + J[1, i] * a[1] + J[2, i] * a[2])"),),
        (T_EQ52, T_POWER),
    ),
    Mutation(
        "j", "Lambda_z halved in the observer's output", "eq. (37)",
        (Edit(OBS, "out.s_o[i] = (out.x_hat_dot[i] - Lz[i] * z[i])",
              "out.s_o[i] = (out.x_hat_dot[i] - 0.5 * Lz[i] * z[i])"),),
        (T_ORACLE,),
    ),
    Mutation(
        "k", "RK4's last stage at t + h/2 instead of t + h", "the integrator (dt)",
        (Edit(PLA, "hs = h if stage == 3 else h2", "hs = h2"),),
        (T_ENERGY,),
    ),
    Mutation(
        "l", "Delta F integrating lambda_d - lambda", "eq. (17)",
        (Edit(OBS, "st.flags[1] = dF + T * (lam - lam_d)",
              "st.flags[1] = dF + T * (lam_d - lam)"),),
        (T_SUMS, T_SIGN31),
    ),
    Mutation(
        "m", "0R_d^T eps in place of 0R_d eps", "eq. (44)",
        (Edit(OBS, "out.R_d[a, 0] * out.eps[0] + out.R_d[a, 1] * out.eps[1] + out.R_d[a, 2]",
              "out.R_d[0, a] * out.eps[0] + out.R_d[1, a] * out.eps[1] + out.R_d[2, a]"),),
        (T_EQ44, T_EQ45),
    ),
)  # fmt: skip


def apply(root: Path, mutation: Mutation) -> None:
    """Make the mutation's substitutions in the copy at root; each old text exactly once."""
    texts: dict[str, str] = {}
    for e in mutation.edits:
        text = texts.get(e.file)
        if text is None:
            text = (root / e.file).read_text()
        count = text.count(e.old)
        if count != 1:
            raise MutationError(e.file, e.old, count)
        texts[e.file] = text.replace(e.old, e.new)
    for file, text in texts.items():
        (root / file).write_text(text)


def copy_repository(dst: Path, src: Path = ROOT) -> None:
    """The parts of the repository the tests need, into dst (no caches)."""
    for name in COPIED:
        s = src / name
        if s.is_dir():
            shutil.copytree(s, dst / name, ignore=IGNORED)
        else:
            shutil.copy2(s, dst / name)


def _environment(root: Path) -> dict[str, str]:
    env = dict(os.environ)
    env["NUMBA_CACHE_DIR"] = str(root / ".numba_cache")  # never the working tree's cache
    env["PYTHONPATH"] = str(root)
    env["PYTHONDONTWRITEBYTECODE"] = "1"
    return env


@dataclass(frozen=True)
class Outcome:
    passed: tuple[str, ...]
    failed: tuple[str, ...]  # failed or errored node ids
    seconds: float
    returncode: int
    timed_out: bool = False
    tail: str = ""  # the end of pytest's output, for the report of a broken run


def run_tests(root: Path, tests: Sequence[str], timeout: float = TIMEOUT) -> Outcome:
    """Run the node ids on the copy at root with its own numba cache; which passed, failed."""
    env = _environment(root)
    check = subprocess.run(
        [sys.executable, "-c", "import sim; print(sim.__file__)"],
        cwd=root, env=env, capture_output=True, text=True, check=False,
    )  # fmt: skip
    if not Path(check.stdout.strip()).resolve().is_relative_to(root.resolve()):
        raise HarnessError(f"the copy imports sim from {check.stdout.strip()!r}, not {root}")
    cmd = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-rfEp", "--tb=no"]
    start = time.perf_counter()
    try:
        proc = subprocess.run(
            [*cmd, *tests], cwd=root, env=env, capture_output=True, text=True,
            timeout=timeout, check=False,
        )  # fmt: skip
    except subprocess.TimeoutExpired:
        return Outcome((), (), time.perf_counter() - start, -1, timed_out=True)
    seconds = time.perf_counter() - start
    passed, failed = [], []
    for line in proc.stdout.splitlines():
        word, _, rest = line.partition(" ")
        node = rest.split(" - ")[0].strip()
        if word == "PASSED":
            passed.append(node)
        elif word in ("FAILED", "ERROR"):
            failed.append(node)
    tail = "\n".join((proc.stdout + proc.stderr).splitlines()[-15:])
    if proc.returncode not in (0, 1) or not (passed or failed):
        raise HarnessError(f"pytest exited with {proc.returncode} on {list(tests)}:\n{tail}")
    return Outcome(tuple(passed), tuple(failed), seconds, proc.returncode, tail=tail)


def run_mutation(mutation: Mutation, src: Path = ROOT) -> Outcome:
    """Copy, mutate and test; the copy (and its numba cache) is removed afterwards."""
    with tempfile.TemporaryDirectory(prefix=f"forcelab-mutant-{mutation.key}-") as tmp:
        root = Path(tmp)
        copy_repository(root, src)
        apply(root, mutation)
        return run_tests(root, mutation.tests)


def baseline(mutations: Sequence[Mutation], src: Path = ROOT) -> Outcome:
    """Every mutation's tests on an unmutated copy: they must all pass."""
    tests = list(dict.fromkeys(t for m in mutations for t in m.tests))
    with tempfile.TemporaryDirectory(prefix="forcelab-baseline-") as tmp:
        root = Path(tmp)
        copy_repository(root, src)
        out = run_tests(root, tests)
    if out.failed or out.timed_out or out.returncode != 0:
        raise HarnessError(f"the unmutated tests do not pass: {list(out.failed)}\n{out.tail}")
    return out


def _caught_by(failed: Sequence[str], ran: Sequence[str]) -> str:
    """The failed tests by function, with how many of its parameter sets failed."""
    by: dict[str, list[str]] = {}
    for node in failed:
        by.setdefault(node.split("[")[0], []).append(node)
    cells = []
    for func, nodes in by.items():
        file, _, name = func.partition("::")
        of = sum(1 for r in ran if r.split("[")[0] == func)
        count = f" ({len(nodes)} of {of})" if of > 1 or "[" in nodes[0] else ""
        cells.append(f"`{Path(file).name}::{name}`{count}")
    return "<br>".join(cells)


def report(base: Outcome, rows: Sequence[tuple[Mutation, Outcome]], total: float) -> str:
    lines = [
        "# Mutations of the one engine",
        "",
        "Written by `scripts/mutants.py` (`.venv/bin/python scripts/mutants.py`): each slip is",
        "made once in a temporary copy of the repository (its own numba cache) and the tests",
        "named for it run there; a slip is caught when one of them fails. Every test named",
        "compares the engine with an independent reference (tests/control_oracle.py's numpy",
        "transcription of eqs. 12-45, pinocchio, closed forms written out in the test).",
        "",
        f"Baseline (the {len(base.passed)} unmutated tests): all pass, {base.seconds:.0f} s.",
        "",
        "| | slip | equation | file | caught by | time [s] |",
        "|---|---|---|---|---|---|",
    ]
    for m, out in rows:
        files = ", ".join(sorted({f"`{e.file}`" for e in m.edits}))
        if out.timed_out:
            caught = "**timeout**"
        elif out.failed:
            caught = _caught_by(out.failed, (*out.failed, *out.passed))
        else:
            caught = "**not caught**"
        lines.append(
            f"| {m.key} | {m.slip} | {m.equation} | {files} | {caught} | {out.seconds:.0f} |"
        )
    lines += ["", f"Total wall time: {total:.0f} s (each copy compiles its kernels afresh).", ""]
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--only", nargs="*", default=None, help="mutation keys, e.g. a d")
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "mutations.md")
    args = parser.parse_args(argv)
    chosen = [m for m in MUTATIONS if args.only is None or m.key in args.only]
    if args.only is not None and len(chosen) != len(set(args.only)):
        raise HarnessError(f"unknown mutation keys in {args.only}")
    start = time.perf_counter()
    base = baseline(chosen)
    print(f"baseline: {len(base.passed)} tests pass ({base.seconds:.0f} s)", flush=True)
    rows = []
    for m in chosen:
        out = run_mutation(m)
        state = "TIMEOUT" if out.timed_out else ("caught" if out.failed else "NOT CAUGHT")
        by = _caught_by(out.failed, (*out.failed, *out.passed)).replace("<br>", ", ")
        print(f"{m.key} {m.slip} [{m.equation}]: {state} {by} ({out.seconds:.0f} s)", flush=True)
        rows.append((m, out))
    total = time.perf_counter() - start
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(report(base, rows, total))
    print(f"wrote {args.out} ({total:.0f} s)")
    return 0 if all(out.failed and not out.timed_out for _, out in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
