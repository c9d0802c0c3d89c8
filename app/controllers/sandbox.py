"""A student's controller in a process of its own (app.controllers.child), driven by the engine.

    box = Sandbox(source_of(Path("mine.py"), "Mine"))      # sim.control.user.ControllerSource
    trace = sim.run("exp1", controller=box)                 # or Engine(settings, box)
    box.close()

`Sandbox` is a sim.control.user.SampledController: the engine calls start, sample and update,
the child answers. An exception of the student's code, a sample that uses more CPU time than
Limits.cpu_per_sample, memory beyond Limits.memory, or a process that ends, is raised as
sim.control.user.ControllerFailed with the reason and the traceback: it stops that run only.
After a failure the child is ended; the next start() begins a fresh one.

Protection, honestly: the child has no network when the kernel allows an unprivileged network
namespace (Sandbox.network == "namespace"; otherwise "socket-disabled": the socket module is
refused, which ordinary code cannot get around but ctypes can). It runs as the server's user:
it can read what that user can read, and may write files. Limits hold its memory (RLIMIT_AS),
its CPU time per sample (a CPU-time timer in the child, and a wall-clock kill by the parent),
its total CPU time (RLIMIT_CPU) and its processes and threads (RLIMIT_NPROC = 0).
"""

from __future__ import annotations

import json
import os
import pickle
import select
import struct
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import numpy as np
from numpy.typing import NDArray

from sim.control.user import ControllerFailed, ControllerSetup, ControllerSource

Vector = NDArray[np.float64]

ROOT = Path(__file__).resolve().parents[2]
#: reset() and update() may take this many times a step's budget (the child's SETUP_SCALE).
SETUP_SCALE = 10.0
#: Longest error message read from the child [bytes].
MAX_ERROR = 64 * 1024


@dataclass(frozen=True)
class Limits:
    """What a controller of one's own may use.

    cpu_per_sample: CPU time of one step() [s] (loading the file and reset() get ten times
    that, app.controllers.child.SETUP_SCALE); memory: address
    space beyond the child's after its imports [bytes]; cpu_total: the child's CPU time in all
    [s]; start_timeout: wall time to start and load [s]; wall_factor and wall_slack: the
    parent's wall-clock bound of a call, cpu_per_sample * wall_factor + wall_slack [s] (the
    machine may be loaded: the CPU budget is the real limit, this one a backstop)."""

    cpu_per_sample: float = 0.2
    memory: int = 512 << 20
    cpu_total: int = 3600
    #: long: the first start after an install (or an edit of a kernel) compiles the
    #: kinematics' kernels in the child (minutes on a loaded machine); the student's code in
    #: it is held by the CPU budget, not by this
    start_timeout: float = 300.0
    wall_factor: float = 5.0
    wall_slack: float = 2.0

    @property
    def wall_per_call(self) -> float:
        return self.cpu_per_sample * self.wall_factor + self.wall_slack


class Sandbox:
    """One controller of one's own in its process (module docstring)."""

    def __init__(
        self,
        source: ControllerSource,
        limits: Limits | None = None,
        stderr: Any = subprocess.DEVNULL,
    ) -> None:
        self.source = source
        self.name = source.name
        self.limits = limits if limits is not None else Limits()
        self.stderr = stderr
        self.network = ""
        self._proc: subprocess.Popen[bytes] | None = None
        self._t = 0.0

    # --- the process -----------------------------------------------------------------------
    def _spawn(self) -> None:
        env = dict(os.environ)
        env["PYTHONPATH"] = os.pathsep.join(p for p in (str(ROOT), env.get("PYTHONPATH", "")) if p)
        env["PYTHONDONTWRITEBYTECODE"] = "1"
        self._proc = subprocess.Popen(
            [sys.executable, "-m", "app.controllers.child"],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=self.stderr, env=env,
            cwd=str(ROOT), bufsize=0, close_fds=True,
        )  # fmt: skip
        lim = self.limits
        args = (
            self.source.path, self.source.cls, self.source.sha256, lim.memory, lim.cpu_total,
            lim.cpu_per_sample,
        )  # fmt: skip
        self._send("load", args)
        reply = self._read(1, lim.start_timeout, "loading")
        if reply == b"E":
            self._error()
        if reply != b"O":
            self._fail(f"the controller's process answered {reply!r} to loading")
        self.network = self._read(16, lim.start_timeout, "loading").decode().strip()

    def close(self) -> None:
        """End the child (idempotent)."""
        proc, self._proc = self._proc, None
        if proc is None:
            return
        try:
            proc.kill()
        except OSError:
            pass
        proc.wait(timeout=5)
        for pipe in (proc.stdin, proc.stdout):
            if pipe is not None:
                pipe.close()

    def __del__(self) -> None:  # a forgotten sandbox does not leave its process behind
        try:
            self.close()
        except Exception:
            pass

    @property
    def alive(self) -> bool:
        return self._proc is not None and self._proc.poll() is None

    # --- the protocol (app.controllers.child) ----------------------------------------------
    def _send(self, op: str, args: Any) -> None:
        assert self._proc is not None and self._proc.stdin is not None
        data = pickle.dumps((op, args), protocol=pickle.HIGHEST_PROTOCOL)
        try:
            self._proc.stdin.write(struct.pack("<I", len(data)) + data)
        except (BrokenPipeError, OSError):
            self._ended()

    def _read(self, n: int, timeout: float, what: str) -> bytes:
        assert self._proc is not None and self._proc.stdout is not None
        out: IO[bytes] = self._proc.stdout
        fd = out.fileno()
        deadline = time.monotonic() + timeout
        buf = b""
        while len(buf) < n:
            left = deadline - time.monotonic()
            ready = select.select([fd], [], [], max(0.0, left))[0] if left > 0 else []
            if not ready:
                self.close()
                raise ControllerFailed(
                    self._t,
                    f"{what} did not answer within {timeout:g} s (an endless loop?); its "
                    "process was stopped",
                )
            part = os.read(fd, n - len(buf))
            if not part:
                self._ended()
            buf += part
        return buf

    def _ended(self) -> None:
        proc = self._proc
        code = proc.wait(timeout=5) if proc is not None else None
        self.close()
        if code is not None and code < 0:
            how = f"was killed by signal {-code}"
            if -code == 24:  # SIGXCPU
                how += f" (its CPU time in all, {self.limits.cpu_total} s, ran out)"
            if -code == 9:
                how += " (out of memory?)"
        else:
            how = f"ended with exit code {code}"
        raise ControllerFailed(self._t, f"the controller's process {how}")

    def _error(self) -> None:
        (n,) = struct.unpack("<I", self._read(4, self.limits.wall_per_call, "the controller"))
        if n > MAX_ERROR:
            self._fail("the controller's process sent an error too long to read")
        try:
            info = json.loads(self._read(n, self.limits.wall_per_call, "the controller"))
            reason, detail = str(info.get("reason", "")), str(info.get("detail", ""))
        except (ValueError, AttributeError):
            reason, detail = "the controller's process sent an unreadable error", ""
        self.close()  # a failed controller's process is not reused
        raise ControllerFailed(self._t, reason, detail)

    def _fail(self, reason: str) -> None:
        self.close()
        raise ControllerFailed(self._t, reason)

    def _call(self, op: str, args: Any, what: str) -> bytes:
        if not self.alive:
            if op != "start":  # a failed run's controller is not resumed: a new run is
                raise ControllerFailed(self._t, "the controller's process has ended")
            self._spawn()
        self._send(op, args)
        scale = 1.0 if op == "sample" else SETUP_SCALE
        kind = self._read(1, self.limits.wall_per_call * scale, what)
        if kind == b"E":
            self._error()
        return kind

    # --- sim.control.user.SampledController --------------------------------------------------
    def start(self, setup: ControllerSetup, q0: Vector, V_hold: Vector | None, D0: Vector) -> None:
        self._t = 0.0
        args = (setup, np.asarray(q0), None if V_hold is None else np.asarray(V_hold), D0)
        if self._call("start", args, "reset()") != b"O":
            self._fail("the controller's process did not confirm reset()")

    def update(self, setup: ControllerSetup) -> None:
        if self._call("update", setup, "update()") != b"O":
            self._fail("the controller's process did not confirm update()")

    def sample(self, t: float, q: Vector, lam: float, D: Vector) -> Vector:
        self._t = t
        kind = self._call("sample", (t, q, lam, np.asarray(D)), f"step() at t = {t:.4f} s")
        if kind != b"V":
            self._fail(f"the controller's process answered {kind!r} to step()")
        data = self._read(48, self.limits.wall_per_call, f"step() at t = {t:.4f} s")
        return np.frombuffer(data, dtype="<f8").astype(float)


__all__ = ["Limits", "Sandbox"]
