"""A one-step lesson file for the tests of the lesson loader, its checks and its schedules."""

from __future__ import annotations

from pathlib import Path

HEAD = """\
+++
id = "t"
number = 50
title = "T"
section = "Section 4.1"
figures = []
objectives = ["o"]

"""

#: A checkpoint any exp2 run meets.
LOOSE_CHECK = """\
[[steps.checkpoints]]
label = "c"
metric = "rms_force_error"
from = 0.5
below = 100.0
"""


def one_step_lesson(
    text: str = "x", setup: str = 'preset = "exp2"', run: float = 1.0, rest: str = LOOSE_CHECK
) -> str:
    """Lesson 50, "t": one step "a" with this text, setup and run, then `rest` (its
    checkpoints, schedule, negative control)."""
    step = f'[[steps]]\nid = "a"\ntitle = "A"\ntext = "{text}"\nrun = {run}\n'
    return f"{HEAD}{step}[steps.setup]\n{setup}\n{rest}+++\nBody.\n"


def write_lesson(directory: Path, text: str) -> Path:
    path = directory / "50-t.md"
    path.write_text(text)
    return path
