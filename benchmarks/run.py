"""How fast is the closed loop? One command, every number measured in this one run:

    .venv/bin/python benchmarks/run.py            # about 8-10 minutes on the lab machine
    .venv/bin/python benchmarks/run.py --quick    # shorter runs, 10-run sweep, no cold compile
    .venv/bin/python benchmarks/run.py --no-sweep --no-live   # the loops only (3-4 minutes)

Prints, for sec5 (T = 0.1 ms, 1 RK4 step per sample) and exp1 (T = 10 ms, 10 RK4 steps,
LuGre): microseconds per closed-loop sample of the one engine (sim.engine.loop.Engine, wall
and thread CPU time), of the same kernels called one sample at a time from Python (Plant.step,
ForceControlObserver.step, task(t): split into its parts), the real-time factor of each
(T / time per sample), MuJoCo (mj_step with RK4 at the same T, same URDF, armature and
damping) stepped with the Python controller (the numpy transcription of eqs. 12-45 kept in
tests/control_oracle.py), with and without MuJoCo's own (soft) contact, and the ratio; the
engine on exp1..exp5 per simulated second; where its time goes (benchmarks/profile.py);
numba's first-call time (cache load) and cold compile time (a fresh cache, in a subprocess);
a measured sweep of 100 sec5 runs of 10 s at T = 0.1 ms on two processes; and the live lab
(benchmarks/live.py: one and two sessions at 1x, and as fast as possible).

Not a test: numbers drift by about 1.5x on the shared machine (each figure is the fastest of a
few repeats; thread CPU time is less moved by the other processes); same-run ratios are what to
trust. MuJoCo is optional (pip install mujoco, or the `bench` extra); without it that part is
skipped.
"""

from __future__ import annotations

import argparse
import math
import multiprocessing
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from sim.control.controller import ForceControlObserver  # noqa: E402
from sim.engine.loop import CHUNK, Engine, initial_configuration  # noqa: E402
from sim.engine.plant import Plant, PlantConfig  # noqa: E402
from sim.engine.trace import Recorder  # noqa: E402
from sim.experiments import get_preset, with_overrides  # noqa: E402
from sim.model.robot import A465, URDF_PATH, RobotKinematics  # noqa: E402
from sim.model.trajectory import unpack  # noqa: E402


def reference_split(name: str, duration: float, repeats: int = 3) -> dict[str, float]:
    """The kernels one sample per call from Python, each part timed; per part the fastest."""
    runs = [_reference_split_once(name, duration) for _ in range(repeats)]
    return {k: min(r[k] for r in runs) for k in runs[0]}


def _reference_split_once(name: str, duration: float) -> dict[str, float]:
    """Plant.step, ForceControlObserver.step and task(t), one sample per Python call."""
    preset = with_overrides(get_preset(name), {"duration": duration})
    robot = A465()
    q0 = initial_configuration(preset, robot)
    plant = Plant(
        robot,
        PlantConfig(
            surface=preset.surface, friction=preset.friction, alpha=preset.alpha,
            beta=preset.beta, max_step=preset.max_step, integrator=preset.integrator,
        ),
        q0,
    )  # fmt: skip
    ctrl = ForceControlObserver(
        RobotKinematics(robot), preset.surface_model, preset.gains, preset.T,
        robot.motors.volt_per_torque,
    )  # fmt: skip
    n = preset.n_samples
    T = preset.T
    parts = dict.fromkeys(("measure", "task", "controller", "plant"), 0.0)
    clock = time.perf_counter
    start = clock()
    for k in range(n):
        t = k * T
        c0 = clock()
        q, lam = plant.measure(T)
        c1 = clock()
        desired = preset.task(t)
        c2 = clock()
        out = ctrl.step(t, q, lam, desired)
        c3 = clock()
        plant.step(out.V, T)
        c4 = clock()
        parts["measure"] += c1 - c0
        parts["task"] += c2 - c1
        parts["controller"] += c3 - c2
        parts["plant"] += c4 - c3
    total = clock() - start
    us = {k: 1e6 * v / n for k, v in parts.items()}
    us["total"] = 1e6 * total / n
    us["T"] = T
    return us


def fast_steady(name: str, duration: float, repeats: int = 5) -> dict[str, float]:
    """The engine: microseconds per sample, steady state (compiled, cache loaded)."""
    preset = with_overrides(get_preset(name), {"duration": duration})
    engine = Engine(preset, "paper")
    engine.advance(10, Recorder(10))  # load or compile
    walls, cpus = [], []
    n = 0
    for _ in range(repeats):
        engine.reset()
        rec = Recorder(preset.n_samples)
        t0, c0 = time.perf_counter(), time.thread_time()
        try:
            while engine.k < preset.n_samples:
                engine.advance(min(CHUNK, preset.n_samples - engine.k), rec)
        except Exception:  # noqa: BLE001 - the printed Section 4 gains diverge: the samples run
            pass
        walls.append(time.perf_counter() - t0)
        cpus.append(time.thread_time() - c0)  # this thread's CPU: less moved by others' load
        n = rec.k
    finished = n == preset.n_samples
    t_des = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for k in range(0, n, CHUNK):  # as run() does it, chunk by chunk
            engine.desired(k, min(n, k + CHUNK))
        t_des.append(time.perf_counter() - t0)
    return {
        "total": 1e6 * min(walls) / n,
        "cpu": 1e6 * min(cpus) / n,
        "median": 1e6 * statistics.median(walls) / n,
        "desired": 1e6 * min(t_des) / n,
        "T": preset.T,
        "finished": float(finished),
    }


def first_call() -> dict[str, float]:
    """Import, construction and the first run in this process (numba loads its cache)."""
    t0 = time.perf_counter()
    from sim.engine.loop import Engine as _Engine

    t1 = time.perf_counter()
    engine = _Engine(get_preset("sec5"))
    t2 = time.perf_counter()
    engine.advance(10, Recorder(10))
    t3 = time.perf_counter()
    engine.advance(10, Recorder(10))
    t4 = time.perf_counter()
    return {"import": t1 - t0, "construct": t2 - t1, "first": t3 - t2, "second": t4 - t3}


COLD = """
import time
c0, w0 = time.process_time(), time.perf_counter()
from sim.engine.runner import run
run("sec5", duration=1e-3)
print(time.perf_counter() - w0, time.process_time() - c0)
"""


def cold_compile() -> tuple[float, float]:
    """Wall and CPU seconds to compile everything from an empty numba cache (subprocess)."""
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        out = subprocess.run(
            [sys.executable, "-c", COLD], cwd=ROOT, env=env, capture_output=True, text=True,
            check=True,
        )  # fmt: skip
    wall, cpu = (float(v) for v in out.stdout.split()[-2:])
    return wall, cpu


def _sweep_job(job: tuple[float, float, float, float]) -> tuple[str, float]:
    """One run of the sweep (in a worker process): sim.study.sweep.evaluate, as the T study
    runs it."""
    from sim.control.controller import Gains
    from sim.study.sweep import evaluate

    T, kp, xi1, duration = job
    s5 = Gains.section5()
    g = s5.with_values(Kp=tuple(kp * v for v in s5.Kp), xi1=xi1 * s5.xi1)
    r = evaluate(T, g, duration, 1.0)
    return r["status"], duration if r["diverged_at"] is None else float(r["diverged_at"])


def sweep_jobs(n_runs: int, duration: float, T: float = 1e-4) -> list[tuple[float, ...]]:
    """n_runs distinct gain sets of Section 5 (Kp and xi1 scaled by 0.6..1.5), all at T."""
    side = math.ceil(math.sqrt(n_runs))
    factors = np.linspace(0.6, 1.5, side)
    grid = [(T, float(a), float(b), duration) for a in factors for b in factors]
    return grid[:n_runs]  # type: ignore[return-value]


def sweep(n_runs: int = 100, duration: float = 10.0, workers: int = 2) -> dict[str, float]:
    """Wall time of n_runs sec5 runs of `duration` s at T = 0.1 ms on a pool of `workers`.

    The unit of work of sim.study.sweep (sim.study.sweep.evaluate: the run and its scores),
    gains varied;
    a concurrent.futures.ProcessPoolExecutor with fork, the compiled loop loaded in the parent
    first, as sim.study.sweep.run_sweep does it.
    """
    from concurrent.futures import ProcessPoolExecutor

    from sim.study.sweep import _warm_up

    _warm_up()
    jobs = sweep_jobs(n_runs, duration)
    ctx = multiprocessing.get_context("fork")
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
        results = list(pool.map(_sweep_job, jobs))
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)  # the workers, once they have ended
    cpu = (after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime)
    return {
        "wall": wall, "cpu": cpu, "runs": float(len(jobs)), "workers": float(workers),
        "finished": float(sum(st == "finished" for st, _ in results)),
        "simulated": float(sum(d for _, d in results)),
    }  # fmt: skip


# --- MuJoCo ---------------------------------------------------------------------------------
def mujoco_model(robot: A465, T: float, contact: bool):  # type: ignore[no-untyped-def]
    """The A465 in MuJoCo from the same URDF, with pinocchio's armature, damping and gravity."""
    import mujoco

    urdf = URDF_PATH.read_text()
    head = urdf.index(">", urdf.index("<robot")) + 1
    tag = (
        '<mujoco><compiler discardvisual="true" fusestatic="false" '
        'balanceinertia="false" strippath="true"/></mujoco>'
    )
    spec = mujoco.MjSpec.from_string(urdf[:head] + tag + urdf[head:])
    if contact:  # the sphere of eq. (47), and a 5 mm ball whose surface is the tool point
        sphere = get_preset("sec5").surface
        spec.worldbody.add_geom(
            type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[sphere.radius, 0, 0], pos=list(sphere.center)
        )
        spec.body("link6").add_geom(  # the tool's z axis points into the surface
            type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.005, 0, 0], pos=[0.0, 0.0, -0.005]
        )
    m = spec.compile()
    m.dof_armature[:] = robot.armature
    m.dof_damping[:] = robot.viscous
    m.opt.gravity[:] = np.asarray(robot.model.gravity.linear)
    m.opt.timestep = T
    m.opt.integrator = mujoco.mjtIntegrator.mjINT_RK4
    return m


def mujoco_loop(contact: bool, duration: float = 0.2, repeats: int = 3) -> dict[str, float]:
    """sec5's controller (Python) driving MuJoCo; per part the fastest of `repeats` runs."""
    runs = [_mujoco_loop_once(contact, duration) for _ in range(repeats)]
    return {k: min(r[k] for r in runs) for k in runs[0]}


def _mujoco_loop_once(contact: bool, duration: float) -> dict[str, float]:
    """sec5's controller in numpy (tests/control_oracle.py, eqs. 12-45) driving MuJoCo."""
    import mujoco

    sys.path.insert(0, str(ROOT / "tests"))
    from control_oracle import OracleObserver

    preset = with_overrides(get_preset("sec5"), {"duration": duration})
    robot = A465()
    m = mujoco_model(robot, preset.T, contact)
    d = mujoco.MjData(m)
    q0 = initial_configuration(preset, robot)
    d.qpos[:] = q0
    mujoco.mj_forward(m, d)
    ctrl = OracleObserver(
        RobotKinematics(robot), preset.surface_model, preset.gains, preset.T,
        robot.motors.volt_per_torque,
    )  # fmt: skip
    n = preset.n_samples
    t = np.arange(n) * preset.T
    block = preset.task.desired(t)
    desired = [unpack(block[k]) for k in range(n)]
    k_volt = robot.motors.torque_per_volt
    clock = time.perf_counter
    t_ctrl = t_step = 0.0
    force = np.zeros(6)
    start, cpu0 = clock(), time.thread_time()
    for k in range(n):
        c0 = clock()
        lam = 0.0
        if contact and d.ncon:
            mujoco.mj_contactForce(m, d, 0, force)
            lam = float(force[0])
        out = ctrl.step(float(t[k]), d.qpos.copy(), lam, desired[k])
        c1 = clock()
        d.qfrc_applied[:] = k_volt * out["V"]
        mujoco.mj_step(m, d)
        c2 = clock()
        t_ctrl += c1 - c0
        t_step += c2 - c1
    total = clock() - start
    cpu = time.thread_time() - cpu0
    # mj_step alone, in a tight loop (the physics' own cost per sample)
    d2 = mujoco.MjData(m)
    d2.qpos[:] = q0
    reps = 2000
    c0 = clock()
    for _ in range(reps):
        mujoco.mj_step(m, d2)
    alone = (clock() - c0) / reps
    # the same with MuJoCo's default, semi-implicit Euler: one evaluation a step, as the
    # engine's AB2 (is RK4's four a handicap? the loop's ratio with it in RK4's place)
    m.opt.integrator = mujoco.mjtIntegrator.mjINT_EULER
    d2.qpos[:] = q0
    d2.qvel[:] = 0.0
    c0 = clock()
    for _ in range(reps):
        mujoco.mj_step(m, d2)
    euler = (clock() - c0) / reps
    m.opt.integrator = mujoco.mjtIntegrator.mjINT_RK4
    return {
        "total": 1e6 * total / n, "cpu": 1e6 * cpu / n, "controller": 1e6 * t_ctrl / n,
        "mj_step": 1e6 * t_step / n,
        "mj_step_alone": 1e6 * alone, "mj_step_euler": 1e6 * euler, "T": preset.T,
    }  # fmt: skip


def rtf(T: float, us: float) -> str:
    return f"{T / (us * 1e-6):7.2f}x"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="short runs, no cold compile")
    ap.add_argument("--no-live", action="store_true", help="skip the live-lab measurement")
    ap.add_argument("--no-sweep", action="store_true", help="skip the sweep of 100 runs")
    args = ap.parse_args()
    q = args.quick
    print(
        f"ForceLab closed-loop benchmark ({os.cpu_count()} cores, load {os.getloadavg()[0]:.1f})\n"
    )

    fc = first_call()
    cold = None if q else cold_compile()

    ref = {"sec5": reference_split("sec5", 0.05 if q else 0.2),
           "exp1": reference_split("exp1", 0.3 if q else 1.0)}  # fmt: skip
    fast = {"sec5": fast_steady("sec5", 0.5 if q else 2.0)}
    for name in ("exp1", "exp2", "exp3", "exp4", "exp5"):
        fast[name] = fast_steady(name, 1.0 if q else 2.0, repeats=3)
    try:
        import mujoco  # noqa: F401

        # 0.1 s: with the paper's gains MuJoCo's soft contact goes unstable at t = 0.12 s
        mj = {c: mujoco_loop(c, 0.05 if q else 0.1) for c in (False, True)}
    except ImportError:
        mj = None
    from benchmarks.profile import profile

    parts = profile("sec5")

    print("us per closed-loop sample (real-time factor = T / time per sample)")
    print(f"{'':38s} {'sec5 (T=0.1 ms)':>22s} {'exp1 (T=10 ms)':>22s}")
    for label, key in (("per call: task(t)", "task"), ("per call: controller", "controller"),
                       ("per call: plant", "plant"),
                       ("per call: measure", "measure")):  # fmt: skip
        print(f"  {label:36s} {ref['sec5'][key]:10.1f}            {ref['exp1'][key]:10.1f}")
    for label, r in (
        ("kernels, one Python call per part", ref),
        ("engine (sim.engine.loop)", fast),
    ):
        s, e = r["sec5"], r["exp1"]
        print(f"  {label:36s} {s['total']:10.1f} {rtf(s['T'], s['total'])} "
              f"{e['total']:10.1f} {rtf(e['T'], e['total'])}")  # fmt: skip
    s5, e1 = fast["sec5"], fast["exp1"]
    print(f"  {'engine, thread CPU time':36s} {s5['cpu']:10.1f} {rtf(s5['T'], s5['cpu'])} "
          f"{e1['cpu']:10.1f} {rtf(e1['T'], e1['cpu'])}")  # fmt: skip
    print(f"  {'  of which desired values':36s} {s5['desired']:10.2f}"
          f"            {e1['desired']:10.2f}")  # fmt: skip
    up_s = ref["sec5"]["total"] / s5["total"]
    up_e = ref["exp1"]["total"] / e1["total"]
    print(f"  {'speed-up engine / per-call':36s} {up_s:10.0f}x           {up_e:10.0f}x")
    if mj is not None:
        for c, label in ((False, "MuJoCo + Python controller, free"),
                         (True, "MuJoCo + Python controller, contact")):  # fmt: skip
            r = mj[c]
            print(f"  {label:36s} {r['total']:10.1f} {rtf(r['T'], r['total'])}"
                  f"   (mj_step {r['mj_step']:.1f}, alone {r['mj_step_alone']:.1f};"
                  f" controller {r['controller']:.1f})")  # fmt: skip
        r = mj[True]
        print(
            f"  {'ratio MuJoCo+Python / engine (sec5)':36s} "
            f"{r['total'] / s5['total']:10.1f}x   (thread CPU: {r['cpu'] / s5['cpu']:.1f}x; "
            f"mj_step alone / engine: {r['mj_step_alone'] / s5['total']:.2f})"
        )
        euler = r["total"] - r["mj_step"] + r["mj_step_euler"]  # RK4's step replaced by Euler's
        print(
            f"  {'  the same with MuJoCo Euler (1 eval.)':36s} {euler / s5['total']:10.1f}x"
            f"   (mj_step alone: Euler {r['mj_step_euler']:.1f}, RK4 {r['mj_step_alone']:.1f})"
        )
    print()
    print("engine, every preset (its own T, the paper's controller), per simulated second:")
    for name, r in fast.items():
        print(f"  {name}: T = {r['T'] * 1e3:g} ms, {r['total']:7.1f} us per sample, "
              f"{r['total'] * 1e-6 / r['T']:.4f} s per simulated s = {rtf(r['T'], r['total'])}"
              f" real time (thread CPU {rtf(r['T'], r['cpu'])})"
              + ("" if r["finished"] else "; diverged before the end (printed gains)"))  # fmt: skip
    print()
    print("engine, sec5, where the time goes (benchmarks/profile.py, us, compiled):")
    for k, v in parts.items():
        print(f"  {k:52s} {v:8.3f}")
    plant = parts[f"plant, one sample (plant_step, {get_preset('sec5').integrator})"]
    rest = parts["whole loop per sample (Engine.advance)"] - plant - parts[
        "  desired values per sample"]  # fmt: skip
    print(f"  {'controller + checks + recording (the remainder)':52s} {rest:8.3f}")
    print()
    print(f"numba first call in this process (cache load): import {fc['import']:.2f} s, "
          f"Engine() {fc['construct']:.2f} s, first run {fc['first']:.2f} s, "
          f"second run {1e3 * fc['second']:.1f} ms")  # fmt: skip
    if cold is not None:
        print(
            f"numba cold compile (empty cache, subprocess): {cold[0]:.1f} s wall, "
            f"{cold[1]:.1f} s CPU"
        )
    if not args.no_sweep:
        n_runs = 10 if q else 100
        sw = sweep(n_runs, 10.0)
        est_ref = sw["simulated"] / 1e-4 * ref["sec5"]["total"] * 1e-6 / sw["workers"]
        print(
            f"sweep: {n_runs} runs of sec5 at T = 0.1 ms, 10 s each "
            f"(sim.study.sweep.evaluate, gains "
            f"varied), {sw['workers']:.0f} processes: {sw['wall']:.1f} s wall measured "
            f"({sw['finished']:.0f} finished, {sw['simulated']:.0f} s simulated; one Python "
            f"call per part: about {est_ref / 3600:.1f} h from its time per sample), "
            f"load {os.getloadavg()[0]:.1f}; CPU of the workers {sw['cpu']:.1f} s = "
            f"{sw['cpu'] / sw['workers']:.1f} s on {sw['workers']:.0f} free cores"
        )
    if not args.no_live:
        from benchmarks.live import report

        print()
        print("\n".join(report(3.0 if q else 6.0)))


if __name__ == "__main__":
    main()
