"""A real ForceLab server for tests: `python -m app.cli serve --port 0`, stopped afterwards."""

from __future__ import annotations

import os
import queue
import re
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TextIO

import pytest

ROOT = Path(__file__).resolve().parents[1]
START_TIMEOUT = 90.0  # [s] importing pinocchio and starting viser on a busy machine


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
    cmd = [sys.executable, "-m", "app.cli", "serve", "--port", "0", "--data-dir", str(data_dir)]
    proc = subprocess.Popen(
        [*cmd, *extra_args],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env={**os.environ, **(env or {})},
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
    if url is None:
        proc.kill()
        pytest.fail("the server did not start:\n" + "".join(seen))
    try:
        yield url
    finally:
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
