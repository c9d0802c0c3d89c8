"""The sandbox's process: one student's controller, behind limits (app.controllers.sandbox).

Started as `python -m app.controllers.child`; it talks to its parent on the pipes it was given
as stdin and stdout (the student's print() goes to stderr). In order, before any code of the
student's runs:

1. no network: an unprivileged network namespace (unshare(CLONE_NEWUSER | CLONE_NEWNET)), done
   first, while the process has one thread (the kernel refuses unshare to a threaded process).
   Inside it there is no interface but a loopback that is down: no connection reaches anything.
   If the kernel refuses, the socket module's constructors are replaced by a refusal instead,
   which stops ordinary Python code but not a determined one (ctypes can call the C library);
   the parent is told which of the two holds ("namespace" or "socket-disabled").
2. limits: RLIMIT_AS (the address space after the imports plus the memory budget), RLIMIT_CPU
   (a backstop on the process's total CPU time), RLIMIT_NPROC 0 (no new process or thread).
3. per sample, a CPU-time budget: ITIMER_PROF fires after that much CPU time of this process
   and its handler raises in the student's code. The parent kills the process if no answer
   comes within a wall-clock bound (code stuck in C, or an `except:` that swallows the alarm).

Messages (module sandbox): parent -> child, 4-byte length + pickle (the parent is trusted);
child -> parent, fixed binary (never pickle: the parent must not unpickle what the student's
code could forge) -- b"V" + 6 float64, b"O", or b"E" + 4-byte length + JSON {reason, detail}.
"""

from __future__ import annotations

import ctypes
import os
import sys

CLONE_NEWUSER = 0x10000000
CLONE_NEWNET = 0x40000000


def _isolate_network() -> bool:
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        return bool(libc.unshare(CLONE_NEWUSER | CLONE_NEWNET) == 0)
    except (OSError, AttributeError):
        return False


# before numpy (its BLAS starts threads) and before anything of the student's
_NETWORK = "namespace" if _isolate_network() else "socket-disabled"
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import json  # noqa: E402
import pickle  # noqa: E402
import resource  # noqa: E402
import signal  # noqa: E402
import struct  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402

from sim.control.user import (  # noqa: E402
    ControllerFailed,
    ControllerSource,
    LocalController,
    load_controller,
)

#: Loading the file and reset() may take this many times the per-sample CPU budget.
SETUP_SCALE = 10.0
#: Longest detail (traceback) sent to the parent [characters].
MAX_DETAIL = 8000


class SampleTimeout(Exception):
    """This sample used more CPU time than its budget."""


def _disable_sockets() -> None:
    import socket

    def refused(*args: Any, **kwargs: Any) -> Any:
        raise PermissionError("network access is disabled for a controller of one's own")

    for name in ("socket", "create_connection", "create_server", "socketpair", "fromfd"):
        setattr(socket, name, refused)
    import _socket

    _socket.socket = refused  # type: ignore[misc,assignment]


def _vm_bytes() -> int:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmSize:"):
                return int(line.split()[1]) * 1024
    return 0


def _limit(memory: int, cpu_total: int) -> None:
    if memory > 0:
        cap = _vm_bytes() + memory
        resource.setrlimit(resource.RLIMIT_AS, (cap, cap))
    if cpu_total > 0:
        resource.setrlimit(resource.RLIMIT_CPU, (cpu_total, cpu_total + 5))
    try:
        resource.setrlimit(resource.RLIMIT_NPROC, (0, 0))
    except (ValueError, OSError):
        pass


def main() -> None:
    proto_in = os.fdopen(os.dup(0), "rb", buffering=0)
    proto_out = os.fdopen(os.dup(1), "wb", buffering=0)
    devnull = os.open(os.devnull, os.O_RDONLY)
    os.dup2(devnull, 0)
    os.dup2(2, 1)  # the student's print() goes to stderr, never into the protocol
    sys.stdout = sys.stderr
    sys.dont_write_bytecode = True

    def read_exact(n: int) -> bytes:
        buf = b""
        while len(buf) < n:
            part = proto_in.read(n - len(buf))
            if not part:
                raise SystemExit(0)  # the parent is gone
            buf += part
        return buf

    def error(reason: str, detail: str = "") -> None:
        data = json.dumps({"reason": reason[:2000], "detail": detail[-MAX_DETAIL:]}).encode()
        proto_out.write(b"E" + struct.pack("<I", len(data)) + data)

    budget = [0.0]
    memory_mb = [0]

    def alarm(signum: int, frame: Any) -> None:
        raise SampleTimeout(f"used more than its CPU time ({what[0]})")

    signal.signal(signal.SIGPROF, alarm)

    what = [""]

    def guarded(scale: float, f: Any, *a: Any) -> Any:
        what[0] = f"{budget[0] * scale * 1e3:g} ms for one call"
        signal.setitimer(signal.ITIMER_PROF, budget[0] * scale)
        try:
            return f(*a)
        finally:
            signal.setitimer(signal.ITIMER_PROF, 0.0)

    local: LocalController | None = None
    while True:
        (n,) = struct.unpack("<I", read_exact(4))
        op, args = pickle.loads(read_exact(n))
        try:
            if op == "load":
                path, cls, sha, memory, cpu_total, per_sample = args
                budget[0] = per_sample
                memory_mb[0] = memory >> 20
                if _NETWORK != "namespace":
                    _disable_sockets()
                _limit(memory, cpu_total)
                source = ControllerSource(path, cls, sha)
                local = LocalController(guarded(SETUP_SCALE, load_controller, source), source.name)
                local.prepare("printed")
                proto_out.write(b"O" + _NETWORK.encode().ljust(16))
            elif op == "start":
                assert local is not None
                setup, q0, V_hold, D0 = args
                first = local.begin(setup, q0, D0)  # the lab's code, outside the budget
                guarded(SETUP_SCALE, local.reset, setup, first, V_hold)
                proto_out.write(b"O")
            elif op == "update":
                assert local is not None
                guarded(SETUP_SCALE, local.update, args)
                proto_out.write(b"O")
            elif op == "sample":
                assert local is not None
                t, q, lam, D = args
                V = guarded(1.0, local.sample, t, q, lam, D)
                proto_out.write(b"V" + np.asarray(V, dtype="<f8").tobytes())
            else:
                error(f"unknown request {op!r}")
        except ControllerFailed as exc:
            cause = exc.__cause__
            if isinstance(cause, SampleTimeout):
                error(f"{exc.reason} (an endless loop?)", exc.detail)
            elif isinstance(cause, MemoryError):
                error(f"{exc.reason} (out of its memory: {memory_mb[0]} MB)", exc.detail)
            else:
                error(exc.reason, exc.detail)
        except SampleTimeout as exc:
            error(f"{exc} (an endless loop?)")
        except MemoryError:
            error(f"out of its memory: {memory_mb[0]} MB")
        except Exception as exc:  # the sandbox's own fault: said, and the process goes on
            error(f"the controller's process failed: {type(exc).__name__}: {exc}")


if __name__ == "__main__":
    main()
