"""A real ForceLab server for tests: `python -m app.cli serve --port 0`, stopped afterwards."""

from __future__ import annotations

import os
import queue
import re
import subprocess
import sys
import threading
import time
import urllib.request
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TextIO

import pytest

ROOT = Path(__file__).resolve().parents[1]
START_TIMEOUT = 90.0  # [s] importing pinocchio and starting viser on a busy machine
#: The teacher token of every test server that is not given one (--teacher-token): a test's
#: observer client sends TEACHER_HEADERS to see every live session (GET /api/live shows others
#: only their own) and to act on every run.
TEST_TEACHER_TOKEN = "forcelab-test-teacher-token"
TEACHER_HEADERS = {"X-Teacher-Token": TEST_TEACHER_TOKEN}
#: The test servers' pages draw without shadows and environment light unless a test asks for
#: `--graphics full` (the scene's and the plots' walks do, whose screenshots are looked at):
#: headless Chromium draws WebGL on the CPU (SwiftShader), where a playing run's frame took
#: 430 ms at 1366 x 768 with them and 170 ms without, and each click waits for frames.
FAST_GRAPHICS = ["--graphics", "fast"]


@contextmanager
def running_server(
    data_dir: Path,
    extra_args: tuple[str, ...] = (),
    log: TextIO | None = None,
    env: dict[str, str] | None = None,
) -> Iterator[str]:
    """Start the server on a free port; yield its base URL (from the line it prints); stop it.

    The server's output goes to `log` when given (an artifact of the browser tests).
    """
    with server_process(data_dir, extra_args, log, env) as (url, _):
        yield url


@contextmanager
def server_process(
    data_dir: Path,
    extra_args: tuple[str, ...] = (),
    log: TextIO | None = None,
    env: dict[str, str] | None = None,
) -> Iterator[tuple[str, subprocess.Popen[str]]]:
    """running_server, yielding (URL, the server's process): a test may kill it (SIGKILL).

    The URL is yielded once GET /api/health answers (the port is bound before it listens).
    """
    cmd = [sys.executable, "-m", "app.cli", "serve", "--port", "0", "--data-dir", str(data_dir)]
    if "--teacher-token" not in extra_args:
        cmd += ["--teacher-token", TEST_TEACHER_TOKEN]
    if "--graphics" not in extra_args:  # (see FAST_GRAPHICS)
        cmd += FAST_GRAPHICS
    proc = subprocess.Popen(
        [*cmd, *extra_args],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        # Every client of a test comes from 127.0.0.1: the per-address bound of live sessions
        # is lifted unless the test sets it (tests/test_hostile.py does).
        env={**os.environ, "FORCELAB_MAX_SESSIONS_PER_ADDRESS": "1000", **(env or {})},
    )
    lines: queue.Queue[str] = queue.Queue()
    assert proc.stdout is not None
    out = proc.stdout

    def pump() -> None:  # the server's output: to the start-up check and to the log
        for line in out:
            lines.put(line)
            if log is not None:
                log.write(line)
                log.flush()

    threading.Thread(target=pump, daemon=True).start()
    url, seen, deadline = None, [], time.monotonic() + START_TIMEOUT
    while url is None and time.monotonic() < deadline and proc.poll() is None:
        try:
            line = lines.get(timeout=0.5)
        except queue.Empty:
            continue
        seen.append(line)
        match = re.search(r"open (http://\S+?)/?\s*$", line)
        url = match.group(1) if match else None
    if url is None or not _healthy(url, proc, deadline):
        proc.kill()
        pytest.fail("the server did not start:\n" + "".join(seen))
    try:
        yield url, proc
    finally:
        if proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(10)


def _healthy(url: str, proc: subprocess.Popen[str], deadline: float) -> bool:
    """Wait until GET /api/health answers 200 (False if the process ends or time runs out)."""
    while time.monotonic() < deadline and proc.poll() is None:
        try:
            with urllib.request.urlopen(f"{url}/api/health", timeout=5) as response:
                if response.status == 200:
                    return True
        except OSError:
            pass
        time.sleep(0.2)
    return False
