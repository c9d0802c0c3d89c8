"""examples/: every script runs as a student runs it (a subprocess, its short-run option) and
prints real numbers of the right order, read back from its output here."""

from __future__ import annotations

import math
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"
NUMBER = r"([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?|nan|inf)"


def run_example(name: str, *args: str) -> str:
    done = subprocess.run(
        [sys.executable, str(EXAMPLES / name), *args],
        cwd=ROOT, capture_output=True, text=True, timeout=180,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    return done.stdout


def number(text: str, label: str) -> float:
    match = re.search(re.escape(label) + r"\s*" + NUMBER, text)
    assert match, f"{label!r} not in:\n{text}"
    value = float(match.group(1))
    assert math.isfinite(value), f"{label} {value}"
    return value


def test_every_example_is_tested_and_documented() -> None:
    scripts = sorted(p.name for p in EXAMPLES.glob("[0-9][0-9]_*.py"))
    assert scripts == [
        "01_sec5_headless.py", "02_friction_mid_run.py", "03_gain_sweep.py",
        "04_controller_by_hand.py",
    ]  # fmt: skip
    readme = (EXAMPLES / "README.md").read_text()
    for script in scripts:
        text = (EXAMPLES / script).read_text()
        assert text.startswith('"""') and f".venv/bin/python examples/{script}" in text
        assert f"**{script}**" in readme


def test_01_sec5_prints_the_papers_measures() -> None:
    out = run_example("01_sec5_headless.py", "--duration", "0.5")
    assert "5000 samples" in out and "status finished" in out
    assert 0.0 <= number(out, "final force error:") < 1.0  # [N] Fig. 21(b): about 0.1 N
    assert 0.0 <= number(out, "final position error:") < 1.0  # [mm] Fig. 19
    assert number(out, "desired force:") == pytest.approx(200.0)  # Fig. 21(a) at t = 0
    assert 0.0 <= number(out, "max orientation error:") < 10.0  # [mrad] Fig. 24


def test_02_injects_the_friction_mid_run_through_the_timeline() -> None:
    out = run_example("02_friction_mid_run.py", "--duration", "0.5")
    assert "t = 0.25 s: friction unpolished_finger -> coulomb, mu 0.47 -> 0.3" in out
    assert "in force at t = 0: unpolished_finger; at t = 0.25 s: coulomb" in out
    rows = {}
    for name in ("before", "after"):
        line = next(x for x in out.splitlines() if x.startswith(name))
        values = [float(v) for v in re.findall(NUMBER, line)]
        assert len(values) == 6 and all(math.isfinite(v) for v in values), line
        rows[name] = values
    for values in rows.values():
        assert 0.0 < values[2] < 10.0 and 0.0 < values[4] < 5.0  # rms force [N], pos [mm]
    before, after = rows["before"][5], rows["after"][5]  # mean |f_f| [N]: the change acted
    assert abs(after - before) > 0.1 * before


def test_03_sweeps_a_gain_into_a_table() -> None:
    out = run_example("03_gain_sweep.py", "--duration", "0.5", "--values", "0,20,40")
    rows = [x.split() for x in out.splitlines() if re.match(r"\s*\d", x)]
    assert [r[0] for r in rows] == ["0", "20", "40"] and all(r[1] == "finished" for r in rows)
    table = [[float(v) for v in r[2:]] for r in rows]
    for values in table:
        assert all(math.isfinite(v) for v in values)
        assert 0.0 < values[1] < 10.0 and 0.0 < values[3] < 50.0  # max |dl| [N], |dx| [mm]
    assert len({values[3] for values in table}) == 3  # the gain reached each run


def test_04_steps_the_controller_by_hand_as_the_engine_does() -> None:
    out = run_example("04_controller_by_hand.py", "--samples", "3")
    assert number(out, "largest |V by hand - V of the engine| over 3 samples:") < 1e-9
    s_lines = [x for x in out.splitlines() if "s     (eq. 16)" in x]
    v_lines = [x for x in out.splitlines() if "V     (eq. 40)" in x]
    assert len(s_lines) == len(v_lines) == 3
    s0 = [float(v) for v in re.findall(NUMBER, s_lines[0].split("=", 1)[1])]
    assert len(s0) == 6 and max(abs(v) for v in s0) < 1e-9  # s(0) = 0: no initial error
    for line in v_lines:
        V = [float(v) for v in re.findall(NUMBER, line.split("=", 1)[1])]
        assert len(V) == 6 and all(math.isfinite(v) and abs(v) < 100.0 for v in V)
    assert 0.0 < number(out, "k = 0  t = 0.000 s  lambda =") < 100.0  # [N], about lambda_d
