"""Where the engine's time goes: each kernel of the one loop timed alone, compiled.

    .venv/bin/python benchmarks/profile.py            # sec5 (T = 0.1 ms); about 30 s
    .venv/bin/python benchmarks/profile.py exp1       # another preset

Each part (kinematics, dynamics, Cholesky, one plant evaluation, the plant's whole sample, the
controller's SVD for cond(J), its LU solve, ...) is called many times in a compiled loop at a
state of the running preset, so that no Python call is timed; the whole loop is timed as the
lab runs it (Engine.advance). Not a test: the fastest of a few repeats, same-run ratios.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np
from numba import njit

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from sim.control.observer import (  # noqa: E402
    ControllerState,
    controller_out,
    controller_work,
    observer_step,
)
from sim.engine.dynamics import (  # noqa: E402
    chain_terms,
    cholesky,
    cholesky_solve,
    cond,
    dynamics,
    kinematics,
    lu_solve,
    workspace,
)
from sim.engine.loop import Engine  # noqa: E402
from sim.engine.plant import (  # noqa: E402
    PS_CONTACT,
    PS_WIDTH,
    evaluate_input,
    evaluate_state,
    plant_step,
    plant_work,
)
from sim.engine.trace import Recorder  # noqa: E402
from sim.experiments import get_preset, with_overrides  # noqa: E402

N = 20000  # calls per timing


@njit(cache=False)
def _t_kinematics(rob, q, reps):  # type: ignore[no-untyped-def]
    wk = workspace(6)
    Rf, pf, J = np.empty((3, 3)), np.empty(3), np.empty((6, 6))
    acc = 0.0
    for r in range(reps):
        q[0] += 1e-12 * (r & 1)  # not loop-invariant
        kinematics(rob, wk, q, Rf, pf, J)
        acc += J[0, 0]
    return acc


@njit(cache=False)
def _t_dynamics(rob, q, dq, reps):  # type: ignore[no-untyped-def]
    wk = workspace(6)
    Rf, pf, J = np.empty((3, 3)), np.empty(3), np.empty((6, 6))
    M, nle, a = np.empty((6, 6)), np.empty(6), np.empty(6)
    kinematics(rob, wk, q, Rf, pf, J)
    acc = 0.0
    for r in range(reps):
        dq[0] += 1e-12 * (r & 1)
        dynamics(rob, wk, dq, Rf, M, nle, a)
        acc += M[0, 0] + nle[0]
    return acc


@njit(cache=False)
def _t_cholesky(M, reps):  # type: ignore[no-untyped-def]
    L, Ld = np.zeros((6, 6)), np.empty(6)
    b, x = np.ones(6), np.empty(6)
    acc = 0.0
    for r in range(reps):
        M[0, 0] += 1e-12 * (r & 1)
        cholesky(M, L, Ld)
        cholesky_solve(L, Ld, b, x)  # the plant does 3 solves here and 1 per input
        cholesky_solve(L, Ld, b, x)
        cholesky_solve(L, Ld, b, x)
        acc += x[0]
    return acc


@njit(cache=False)
def _t_solve(M, reps):  # type: ignore[no-untyped-def]
    L, Ld = np.zeros((6, 6)), np.empty(6)
    b, x = np.ones(6), np.empty(6)
    cholesky(M, L, Ld)
    acc = 0.0
    for r in range(reps):
        b[0] += 1e-12 * (r & 1)
        cholesky_solve(L, Ld, b, x)
        acc += x[0]
    return acc


@njit(cache=False)
def _t_evaluate(P, q, dq, w, V, reps, with_state):  # type: ignore[no-untyped-def]
    return _evaluate_loop(P, plant_work(6), q, dq, w, V, reps, with_state)


@njit(cache=False, _nrt=False)  # as in the loop: the inlined kernels without reference counts
def _evaluate_loop(P, B, q, dq, w, V, reps, with_state):  # type: ignore[no-untyped-def]
    evaluate_state(0.0, q, dq, w, P, B)
    acc = 0.0
    for r in range(reps):
        q[0] += 1e-12 * (r & 1)
        if with_state:
            evaluate_state(0.0, q, dq, w, P, B)
        evaluate_input(V, P, B, True)
        acc += B.ev[0]
    return acc


@njit(cache=False)
def _t_plant_step(P, q, dq, w, V, h, reps):  # type: ignore[no-untyped-def]
    """One sample of the plant (RK4 with V held), as the loop calls it (fresh evaluation)."""
    ps = np.zeros(PS_WIDTH)
    ps[PS_CONTACT] = 1.0
    return _plant_step_loop(
        P, plant_work(6), plant_work(6), q, dq, w, V, h, reps, ps, np.zeros(3), np.zeros((16, 4))
    )


@njit(cache=False, _nrt=False)
def _plant_step_loop(P, B, H, q, dq, w, V, h, reps, ps, info, events):  # type: ignore[no-untyped-def]
    evaluate_state(0.0, q, dq, w, P, B)
    acc = 0.0
    for _ in range(reps):
        plant_step(P, B, H, q, dq, w, ps, V, 1, h, info, events, True)
        acc += ps[1]
    return acc


@njit(cache=False)
def _t_observer(g, crob, smodel, vpt, T, q, lam, D, st, reps):  # type: ignore[no-untyped-def]
    """One sample of the control-observer (eqs. 12-45, the paper variant), as the loop runs it."""
    return _observer_loop(g, crob, smodel, vpt, T, q, lam, D, st, reps, controller_out(),
                          controller_work())  # fmt: skip


@njit(cache=False, _nrt=False)
def _observer_loop(g, crob, smodel, vpt, T, q, lam, D, st, reps, out, W):  # type: ignore[no-untyped-def]
    acc = 0.0
    for r in range(reps):
        q[0] += 1e-12 * (r & 1)
        # (the paper's observer, first-order orientation, observed velocity, eta >= 0)
        observer_step(
            g, True, False, False, True, crob, smodel, vpt, T, 0.5, q, lam, D, 0, st, out, W
        )
        acc += out.V[0]
    return acc


@njit(cache=False)
def _t_cond(J, reps):  # type: ignore[no-untyped-def]
    """Warm-started from its own last result, as in the loop. J moves between calls (as
    _t_lu's right-hand side and the observer's q do): on the same J every call the warm start
    is already converged and the sweep skips all 15 rotations, half the cost of a sample's,
    where J changes by about 1e-5 a sample (the rotations' cost does not depend on how much)."""
    Vs, Aw, d2 = np.eye(6), np.empty((6, 6)), np.empty(6)
    acc = 0.0
    for r in range(reps):
        J[0, 0] += 1e-12 * (1 - 2 * (r & 1))
        acc += cond(J, Vs, Aw, d2)
    return acc


@njit(cache=False)
def _t_lu(J, b, reps):  # type: ignore[no-untyped-def]
    LU, piv, x = np.empty((6, 6)), np.empty(6, dtype=np.int64), np.empty(6)
    acc = 0.0
    for r in range(reps):
        b[0] += 1e-12 * (r & 1)
        lu_solve(J, b, LU, piv, x)
        acc += x[0]
    return acc


@njit(cache=False)
def _t_dot(J, b, reps):  # type: ignore[no-untyped-def]
    """One 6x6 matrix-vector product, written out."""
    y = np.empty(6)
    acc = 0.0
    for r in range(reps):
        b[0] += 1e-12 * (r & 1)
        for i in range(6):
            s = 0.0
            for j in range(6):
                s += J[i, j] * b[j]
            y[i] = s
        acc += y[0]
    return acc


def best_us(fn, *args, repeats: int = 5) -> float:  # type: ignore[no-untyped-def]
    """Microseconds per call, the fastest of `repeats` timings of N calls."""
    walls = []
    for _ in range(repeats):
        a = [x.copy() if isinstance(x, np.ndarray) else x for x in args]
        t0 = time.thread_time()  # CPU time of this thread: not the other engineers' load
        fn(*a)
        walls.append(time.thread_time() - t0)
    reps = [x for x in args if isinstance(x, int) and not isinstance(x, bool)][-1]
    return 1e6 * min(walls) / reps


def state_of(name: str, t_state: float) -> Engine:
    """An engine of the preset after t_state seconds of the run."""
    p = get_preset(name)
    engine = Engine(p)
    n = int(round(t_state / p.T))
    engine.advance(n, Recorder(n))
    return engine


def profile(name: str = "sec5", t_state: float = 0.5) -> dict[str, float]:
    """Microseconds per call of each part, and per sample of the whole loop."""
    engine = state_of(name, t_state)
    P = engine._P
    rob = P.chain
    q, dq, w = engine.q.copy(), engine.dq.copy(), engine.w.copy()
    out0 = engine.output()
    V = out0.V.copy() if out0 is not None else np.zeros(6)
    terms = chain_terms(engine.plant_chain, q, dq)
    M, J = terms["M"], terms["J"]
    out: dict[str, float] = {}
    D = engine.desired(engine.k, engine.k + 1).copy()
    lam = float(engine.plant_state().lam)

    def observer(reps: int) -> float:  # the controller's state as the run left it, copied
        st = ControllerState(*(a.copy() for a in engine._cst))
        ctrl = (engine._g, engine._crob, engine._smodel, engine.chain.volt_per_torque)
        t0 = time.thread_time()
        _t_observer(*ctrl, engine.settings.T, q.copy(), lam, D, st, reps)
        return time.thread_time() - t0

    observer(10)
    # warm up (compile) every timing loop once
    for fn, args in (
        (_t_kinematics, (rob, q, 10)), (_t_dynamics, (rob, q, dq, 10)), (_t_cholesky, (M, 10)),
        (_t_solve, (M, 10)), (_t_evaluate, (P, q, dq, w, V, 10, True)),
        (_t_plant_step, (P, q, dq, w, V, engine._h, 10)),
        (_t_plant_step, (P._replace(ab2=not P.ab2), q, dq, w, V, engine._h, 10)),
        (_t_cond, (J, 10)),
        (_t_lu, (J, np.ones(6), 10)), (_t_dot, (J, np.ones(6), 10)),
    ):  # fmt: skip
        fn(*[x.copy() if isinstance(x, np.ndarray) else x for x in args])
    out["kinematics (fk, J)"] = best_us(_t_kinematics, rob, q, N)
    out["dynamics (RNEA: C qd + g, Jdot qd; CRBA: M)"] = best_us(_t_dynamics, rob, q, dq, N)
    out["Cholesky of M + 3 solves"] = best_us(_t_cholesky, M, N)
    out["one Cholesky solve"] = best_us(_t_solve, M, N)
    out["plant evaluation, state part (evaluate_state)"] = best_us(
        _t_evaluate, P, q, dq, w, V, N, True
    ) - best_us(_t_evaluate, P, q, dq, w, V, N, False)
    out["plant evaluation, input part (evaluate_input)"] = best_us(
        _t_evaluate, P, q, dq, w, V, N, False
    )
    for integrator in ("rk4", "ab2"):  # both, whichever the preset uses
        out[f"plant, one sample (plant_step, {integrator})"] = best_us(
            _t_plant_step, P._replace(ab2=integrator == "ab2"), q, dq, w, V, engine._h,
            N // engine._nsub,
        )  # fmt: skip
    out["controller sample (observer_step, paper)"] = 1e6 * min(observer(N) for _ in range(5)) / N
    out["cond(J) (one-sided Jacobi, warm)"] = best_us(_t_cond, J, N)
    out["LU solve J^-1 s_o"] = best_us(_t_lu, J, np.ones(6), N)
    out["one 6x6 matvec"] = best_us(_t_dot, J, np.ones(6), N)
    # the whole loop, as the lab steps it, and the desired values alone
    p = with_overrides(get_preset(name), {"duration": 1.0})
    whole = Engine(p)
    walls, des = [], []
    for _ in range(3):
        whole.reset()
        rec = Recorder(p.n_samples)
        t0 = time.thread_time()
        whole.advance(p.n_samples, rec)
        walls.append(time.thread_time() - t0)
        t0 = time.thread_time()
        for k in range(0, p.n_samples, 1000):
            whole.desired(k, min(p.n_samples, k + 1000))
        des.append(time.thread_time() - t0)
    out["whole loop per sample (Engine.advance)"] = 1e6 * min(walls) / p.n_samples
    out["  desired values per sample"] = 1e6 * min(des) / p.n_samples
    return out


def main() -> None:
    name = sys.argv[1] if len(sys.argv) > 1 else "sec5"
    out = profile(name)
    print(f"engine kernels, {name}, us per call (fastest of 5 x {N} calls, compiled)")
    for k, v in out.items():
        print(f"  {k:52s} {v:8.3f}")
    whole = out["whole loop per sample (Engine.advance)"]
    plant = out[f"plant, one sample (plant_step, {get_preset(name).integrator})"]
    rest = whole - plant - out["  desired values per sample"]
    print(f"  {'controller + checks + recording + chunk calls':52s} {rest:8.3f}  (the remainder)")


if __name__ == "__main__":
    main()
