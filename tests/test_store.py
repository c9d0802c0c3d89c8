"""The run store: schema migration, names, deletion, seed and code version, atomic files."""

from __future__ import annotations

import os
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from app.runs import store as store_module
from app.runs.store import RUN_SEED, RunBusy, RunStore, StoreError, check_name, code_version
from sim.engine.runner import run
from sim.experiments import PRESETS, with_overrides
from tests.serving import ROOT

#: The runs table as the first ForceLab made it (before names, seeds and code versions).
OLD_SCHEMA = """
CREATE TABLE runs (
    id TEXT PRIMARY KEY, source TEXT NOT NULL, preset TEXT NOT NULL, controller TEXT NOT NULL,
    settings TEXT NOT NULL, status TEXT NOT NULL, progress REAL NOT NULL DEFAULT 0,
    created REAL NOT NULL, started REAL, finished REAL, metrics TEXT, events TEXT, error TEXT
);
INSERT INTO runs (id, source, preset, controller, settings, status, progress, created,
                  metrics, events)
VALUES ('00aa11bb22cc', 'api', 'exp1', 'paper', '{"xi2": 0.001}', 'done', 1.0, 1.5,
        '{"samples": 20}', '[{"t": 0.0, "kind": "load", "detail": {}}]');
"""


def test_an_old_database_gains_the_new_columns_and_keeps_its_runs(tmp_path: Path) -> None:
    db = sqlite3.connect(tmp_path / "forcelab.sqlite")
    db.executescript(OLD_SCHEMA)
    db.close()
    store = RunStore(tmp_path)
    with sqlite3.connect(store.db_path) as db:
        columns = [row[1] for row in db.execute("PRAGMA table_info(runs)")]
    assert columns[-6:] == ["name", "seed", "code_version", "owner", "process", "decimation"]
    rec = store.get("00aa11bb22cc")
    assert rec is not None
    assert (rec.name, rec.seed, rec.code_version) == ("", None, None)  # unknown for old runs
    assert rec.decimation is None  # every sample (no run of an older store was decimated)
    assert rec.settings == {"xi2": 0.001}
    assert rec.metrics == {"samples": 20}
    RunStore(tmp_path)  # opening again changes nothing
    new = store.create("exp2", "paper", {}, name="after the migration")
    assert store.get(new).name == "after the migration"  # type: ignore[union-attr]


def test_a_new_run_records_seed_and_code_version(tmp_path: Path) -> None:
    store = RunStore(tmp_path)
    rec = store.get(store.create("exp1", "paper", {}))
    assert rec is not None
    assert rec.seed == RUN_SEED == 0
    assert rec.code_version == code_version()
    assert rec.code_version.startswith("forcelab ")


def test_code_version_names_the_git_commit_of_this_checkout() -> None:
    version = code_version()
    try:
        head = subprocess.run(
            ["git", "rev-parse", "HEAD"],
            cwd=Path(store_module.__file__).parent,
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("not a git checkout")
    assert f"+git {head[:12]}" in version


def test_code_version_without_git_is_the_package_version(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setenv("PATH", "/nonexistent")
    code_version.cache_clear()
    try:
        assert "+git" not in code_version()
        assert code_version().startswith("forcelab")
    finally:
        code_version.cache_clear()


def test_runs_are_deterministic_so_the_seed_reproduces_them() -> None:
    """The docstring's claim: the same preset and settings give the same trace, bit for bit."""
    preset = with_overrides(PRESETS["exp1"], {"duration": 0.1})
    a, b = run(preset), run(preset)
    for key in a.data:
        np.testing.assert_array_equal(a.data[key], b.data[key])


@pytest.mark.parametrize(
    ("name", "ok"),
    [
        ("exp1 with friction", "exp1 with friction"),
        ("  padded  ", "padded"),
        ("ü" * 80, "ü" * 80),
        ("", None),
        ("   ", None),
        ("x" * 81, None),
        ("tab\there", None),
        ("new\nline", None),
        ("bell\x07", None),
    ],
)
def test_names_are_1_to_80_printable_characters(name: str, ok: str | None) -> None:
    if ok is None:
        with pytest.raises(StoreError):
            check_name(name)
    else:
        assert check_name(name) == ok


def test_rename_and_filter_by_name(tmp_path: Path) -> None:
    store = RunStore(tmp_path)
    a = store.create("exp1", "paper", {})
    b = store.create("exp2", "paper", {})
    assert store.rename(a, "Friction 50%_on").name == "Friction 50%_on"
    store.rename(b, "no friction")
    assert [r.id for r in store.list(name="friction")] == [b, a]  # any case, newest first
    assert [r.id for r in store.list(name="50%_")] == [a]  # % and _ are literal
    assert store.list(name="%") == [store.get(a)]
    with pytest.raises(KeyError):
        store.rename("0123456789ab", "nobody")
    with pytest.raises(StoreError):
        store.rename(a, "")
    assert store.get(a).name == "Friction 50%_on"  # type: ignore[union-attr]


def test_delete_removes_row_and_files_and_refuses_running_runs(tmp_path: Path) -> None:
    store = RunStore(tmp_path)
    trace = run(with_overrides(PRESETS["exp1"], {"duration": 0.05}))
    rid = store.create("exp1", "paper", {"duration": 0.05})
    with pytest.raises(RunBusy):
        store.delete(rid)  # queued
    store.save_trace(rid, trace)
    store.update(rid, status="done")
    assert store.trace_npz(rid).exists()
    store.delete(rid)
    assert store.get(rid) is None
    assert not store.run_dir(rid).exists()
    with pytest.raises(KeyError):
        store.delete(rid)


@pytest.mark.parametrize("bad", ["../etc", "ABC", "", "a/b", "0" * 33, "..", "x1"])
def test_ids_are_hex_before_they_become_paths(tmp_path: Path, bad: str) -> None:
    store = RunStore(tmp_path)
    with pytest.raises(StoreError):
        store.run_dir(bad)
    with pytest.raises(StoreError):
        store.delete(bad)


def test_a_directory_left_by_a_crashed_delete_is_removed_on_open(tmp_path: Path) -> None:
    store = RunStore(tmp_path)
    kept = store.create("exp1", "paper", {})
    store.run_dir(kept).mkdir(parents=True)
    orphan = store.run_dir("0123456789ab")
    orphan.mkdir(parents=True)
    (orphan / "trace.csv").write_text("t\n")
    RunStore(tmp_path)
    assert orphan.exists()  # written a moment ago: another process may be importing into it
    old = time.time() - store_module.ORPHAN_GRACE_S - 1.0
    os.utime(orphan, (old, old))  # the crash was longer ago than the grace
    RunStore(tmp_path)
    assert not orphan.exists()
    assert store.run_dir(kept).exists()


def _set_process(store: RunStore, run_id: str, token: str) -> None:
    with sqlite3.connect(store.db_path) as db:
        db.execute("UPDATE runs SET process = ? WHERE id = ?", (token, run_id))


#: Another process on the same store: opens it, says its token, waits for its stdin to close.
_OTHER = (
    "import sys; from app.runs.store import RunStore, process_token\n"
    "RunStore(sys.argv[1]); print(process_token(), flush=True); sys.stdin.read()\n"
)


def _other_process(data_dir: Path) -> tuple[subprocess.Popen[str], str]:
    proc = subprocess.Popen(
        [sys.executable, "-c", _OTHER, str(data_dir)],
        cwd=ROOT, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
    )  # fmt: skip
    assert proc.stdout is not None
    return proc, proc.stdout.readline().strip()


def test_opening_the_store_interrupts_only_the_runs_of_processes_that_ended(
    tmp_path: Path,
) -> None:
    """Several processes share one store (several `forcelab serve` on one data dir): one
    opening it must not mark the runs another is computing as interrupted, only those whose
    process is gone (killed: its lock is dropped by the kernel)."""
    store = RunStore(tmp_path)
    other, token = _other_process(tmp_path)
    try:
        assert token != store_module.process_token()
        assert store_module.process_alive(tmp_path, token)
        mine = store.create("exp1", "paper", {})  # this process: alive
        theirs = store.create("exp1", "paper", {})
        _set_process(store, theirs, token)
        store.update(theirs, status="running")
        RunStore(tmp_path)
        assert [store.get(r).status for r in (mine, theirs)] == ["queued", "running"]  # type: ignore[union-attr]
        assert (tmp_path / "procs" / f"{token}.lock").exists()
    finally:
        other.kill()  # as a crash: no cleanup
        other.wait()
    assert not store_module.process_alive(tmp_path, token)
    again = RunStore(tmp_path)
    lost = again.get(theirs)
    assert lost is not None and lost.status == "interrupted"
    assert lost.error == "the server stopped"
    assert again.get(mine).status == "queued"  # type: ignore[union-attr]
    assert not (tmp_path / "procs" / f"{token}.lock").exists()  # a gone process: forgotten
    locks = [p.name for p in (tmp_path / "procs").iterdir()]
    assert locks == [f"{store_module.process_token()}.lock"]
    assert not store_module.process_alive(tmp_path, "")  # a row of an older ForceLab


def test_a_forked_child_is_another_process_and_leaves_the_parents_lock_held(
    tmp_path: Path,
) -> None:
    RunStore(tmp_path)
    parent = store_module.process_token()
    read, write = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child: report, then leave without running the parent's cleanups
        alive = store_module.process_alive(tmp_path, parent)
        os.write(write, f"{store_module.process_token()} {alive}".encode())
        os._exit(0)
    os.close(write)
    os.waitpid(pid, 0)
    child, alive = os.read(read, 100).decode().split()
    os.close(read)
    assert child != parent and alive == "True"
    assert store_module.process_alive(tmp_path, parent)  # the child closed its copy only


def test_a_temporary_file_of_a_live_process_is_kept_when_a_store_opens(tmp_path: Path) -> None:
    store = RunStore(tmp_path)
    run_id = store.create("exp1", "paper", {})
    folder = store.run_dir(run_id)
    folder.mkdir(parents=True)
    other, token = _other_process(tmp_path)
    try:
        theirs = folder / f".trace.npz.{token}.abc123.tmp"  # being written by the other
        mine = folder / f".trace.csv.{store_module.process_token()}.abc123.tmp"
        for path in (theirs, mine):
            path.write_bytes(b"\0" * 10)
        again = RunStore(tmp_path)
        assert theirs.exists() and mine.exists() and again.cleaned == 0
    finally:
        other.kill()
        other.wait()
    again = RunStore(tmp_path)  # its process ended: the file is a crash's
    assert mine.exists() and not theirs.exists() and again.cleaned == 10


def test_save_arrays_round_trips_and_writes_the_csv(tmp_path: Path) -> None:
    store = RunStore(tmp_path)
    trace = run(with_overrides(PRESETS["exp1"], {"duration": 0.05}))
    a = store.create("exp1", "paper", {})
    store.save_trace(a, trace)
    arrays = store.load_arrays(a)
    b = store.create("exp1", "paper", {})
    store.save_arrays(b, arrays)
    again = store.load_arrays(b)
    assert set(again) == set(arrays)
    for key in arrays:
        np.testing.assert_array_equal(again[key], arrays[key])
    assert store.ensure_csv(b).read_text() == store.ensure_csv(a).read_text()
    assert not list(store.run_dir(b).glob(".*.tmp"))  # no temporary file left behind
