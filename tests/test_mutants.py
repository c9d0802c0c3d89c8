"""The mutation harness (scripts/mutants.py): it refuses a substitution it cannot make exactly
once, its substitutions still match today's engine, and (slow) every slip it makes is caught."""

from __future__ import annotations

import importlib.util
import re
import shutil
import sys
from pathlib import Path
from types import ModuleType

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def harness() -> ModuleType:
    spec = importlib.util.spec_from_file_location("mutants", ROOT / "scripts" / "mutants.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["mutants"] = module  # dataclasses look their module up
    spec.loader.exec_module(module)
    return module


def test_a_substitution_not_found_exactly_once_is_refused(
    harness: ModuleType, tmp_path: Path
) -> None:
    """Old text missing (0 times) or ambiguous (2 times): MutationError, and no file written
    (not even the edits before the refused one)."""
    (tmp_path / "sim").mkdir()
    f = tmp_path / "sim" / "k.py"
    f.write_text("a = x + 1\nb = x + 1\n")
    M, E = harness.Mutation, harness.Edit
    missing = M("z", "slip", "eq. (0)", (E("sim/k.py", "a = x", "a = -x"),
                                          E("sim/k.py", "c = x", "c = -x")), ())  # fmt: skip
    with pytest.raises(harness.MutationError, match="occurs 0 times"):
        harness.apply(tmp_path, missing)
    twice = M("z", "slip", "eq. (0)", (E("sim/k.py", "x + 1", "x - 1"),), ())
    with pytest.raises(harness.MutationError, match="occurs 2 times"):
        harness.apply(tmp_path, twice)
    assert f.read_text() == "a = x + 1\nb = x + 1\n"
    harness.apply(tmp_path, M("z", "slip", "eq. (0)", (E("sim/k.py", "a = x", "a = -x"),), ()))
    assert f.read_text() == "a = -x + 1\nb = x + 1\n"


def test_every_mutation_matches_the_engine_and_names_existing_tests(
    harness: ModuleType, tmp_path: Path
) -> None:
    """Each mutation's old texts occur exactly once in today's files (an edit of the engine
    that moves them fails here, fast, not after an hour of mutants), its new text differs,
    and each test it names is defined in its file."""
    assert len({m.key for m in harness.MUTATIONS}) == len(harness.MUTATIONS)
    for m in harness.MUTATIONS:
        root = tmp_path / m.key
        for e in m.edits:
            assert e.old != e.new, m.key
            (root / e.file).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / e.file, root / e.file)
        harness.apply(root, m)
        for e in m.edits:
            assert e.new in (root / e.file).read_text()
        assert m.tests, m.key
        for node in m.tests:
            file, _, name = node.partition("::")
            assert re.search(rf"^def {re.escape(name)}\(", (ROOT / file).read_text(), re.M), node


@pytest.mark.slow
def test_every_mutation_is_caught(harness: ModuleType, tmp_path: Path) -> None:
    """The whole harness: the unmutated tests pass, then every slip fails one of its tests
    (about half an hour: each copy compiles the kernels afresh)."""
    out = tmp_path / "mutations.md"
    assert harness.main(["--out", str(out)]) == 0, out.read_text()
    text = out.read_text()
    assert "not caught" not in text and "timeout" not in text
    assert text.count("\n| ") == len(harness.MUTATIONS) + 1  # the header and one row each
