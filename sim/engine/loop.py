"""The one engine: plant, sensors, controller and task stepping together at T, compiled.

    engine = Engine(get_preset("sec5"))          # any object with a preset's fields
    rec = Recorder(engine.settings.n_samples)
    engine.advance(1000, rec)                     # 1000 samples in one compiled call, no GIL
    engine.apply(replace(engine.settings, friction=LuGreFriction()))   # from the next sample on
    engine.plant_state(), engine.output()         # what a snapshot reads

One sample k (t = k T), in `run_chunk`:
  1. sensors (sim.engine.sensors): q and lambda of the plant's state as the encoders and the
     force sensor report them;
  2. controller: sim.control.observer.observer_step (the paper's control-observer, eqs.
     12-45) or sim.control.baselines.model_based_step, with the desired values of sample k
     (the task's kernel, sim.model.trajectory, computed per block before the call); or a
     controller of one's own (sim.control.user, kind 2): the engine measures with the same
     sensors_measure, asks it for V, and run_chunk does the rest for that one sample;
  3. the divergence checks of sim.engine.limits (NaN, |phi|, cond(J), joint limits, |V|), in
     that order; a failing sample is not recorded;
  4. the row of sample k in the OUT layout of sim.engine.trace;
  5. the plant (sim.engine.plant.plant_step): V held for T, RK4 in ceil(T / max_step) steps.

The settings object is read by field only: T, gains, task, surface, surface_model, friction,
joint_friction, perturbation, max_step, alpha, beta, q_guess, n_samples, sensors (ideal if
absent) and contact ("bilateral" if absent; "unilateral" lets the tool lift off, eq. 52).
`apply` takes a whole new settings object and applies what changed from the next sample on;
T, the task, q_guess, plant, start, orientation_error0, position_error0, velocity (the
observer's x_hat dot or a backward difference of q) and quaternion_hemisphere need a restart
(RestartNeeded), and so does the controller (an argument of the engine, not a setting). A run
starts as sim.engine.initial says for settings.start: "rest" holds V_hold from before the first
sample and starts the controller's integral at sigma(0), so that lambda(0) = lambda_d(0) at
rest; "zero" holds V = 0.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numba import njit
from numpy.typing import NDArray

from sim.control.baselines import ModelBased, model_based_step
from sim.control.controller import (
    CONTROLLER_NAMES,
    Controller,
    ControllerOutput,
    ForceControlObserver,
    ModelBasedController,
    output_from,
)
from sim.control.external import external_step
from sim.control.observer import (
    CO_WIDTH,
    S_COND,
    S_DELTA_F,
    S_ETA,
    S_LAM,
    S_LAM_D,
    ControllerState,
    controller_out,
    controller_state,
    controller_work,
    observer_step,
    save_out,
)
from sim.control.user import ControllerSetup, SampledController, is_user_name
from sim.engine import limits
from sim.engine.dynamics import Chain, axis_rotation
from sim.engine.initial import initial_state
from sim.engine.limits import DivergenceError
from sim.engine.plant import (
    MAX_EVENTS,
    PO_FF,
    PO_WIDTH,
    PS_HIST,
    ContactError,
    ContactState,
    PlantEvent,
    PlantParams,
    evaluate_state,
    plant_status,
    plant_step,
    plant_work,
    save_outputs,
    state_from,
    substeps,
)
from sim.engine.sensors import SensorMemory, Sensors, sensors_measure
from sim.engine.trace import (
    O_COND,
    O_DELTA_F,
    O_DR,
    O_DX,
    O_DXDOT,
    O_ETA,
    O_FF,
    O_LAMBDA,
    O_LAMBDA_D,
    O_ORIENT,
    O_P,
    O_PD,
    O_PHI,
    O_Q,
    O_RD,
    O_RN,
    O_S,
    O_S1,
    O_SD,
    O_SIGMA,
    O_T,
    O_V,
    O_Z,
    O_ZDOT,
    Event,
    Recorder,
)
from sim.model.kernel import KERNEL
from sim.model.robot import A465

Vector = NDArray[np.float64]

#: The controllers: kind (0 the control-observer, 1 the model-based baseline), paper observer
#: (eq. 23, else ref. [10]), second-order orientation (eq. 46, else eq. 44).
CONTROLLERS: dict[str, tuple[int, bool, bool]] = {  # keys: CONTROLLER_NAMES
    "paper": (0, True, False),
    "ref10": (0, False, False),
    "quat2": (0, True, True),
    "model_based": (1, True, False),
}
#: The model-based baseline's default gains and beliefs (RunSettings.model_based overrides).
MODEL_BASED = ModelBased()
assert set(CONTROLLERS) == set(CONTROLLER_NAMES)
CHUNK = 1000  # samples per compiled call in run() (progress is reported between chunks)
#: Samples of desired values computed at once for the short calls of the live lab.
DESIRED_BLOCK = 256
#: Fields of the settings a running engine cannot change (a new run is needed).
RESTART_FIELDS = (
    "T", "task", "q_guess", "plant", "start", "orientation_error0", "position_error0",
    "velocity", "quaternion_hemisphere",
)  # fmt: skip
#: Fields of the settings `Engine.apply` changes between two samples (from the next one on),
#: each with the kind of the event that logs such a change: the gains, the controller's model
#: of the surface, or the plant (the true surface, friction, sensors, contact, integration).
LIVE_FIELDS = {
    "gains": "gains", "model_based": "gains", "surface": "plant", "surface_model": "surface_model",
    "friction": "plant", "joint_friction": "plant", "perturbation": "plant",
    "max_step": "plant", "alpha": "plant", "beta": "plant", "sensors": "plant",
    "contact": "plant", "integrator": "plant",
}  # fmt: skip


class RestartNeeded(ValueError):
    """A change the engine cannot make between two samples (names the field)."""

    def __init__(self, field: str) -> None:
        super().__init__(f"changing {field} needs a restart of the run (t = 0)")
        self.field = field


@njit(cache=True, error_model="numpy", nogil=True)  # other threads run meanwhile
def run_chunk(
    k0, k1, T, nsub, h, P, kind, g, mb, paper_observer, second_order, difference, positive_eta,
    crob, smodel, vpt, cviscous, sp, smem, noise, lower, upper, phi_limit, cond_limit, v_limit,
    D, q, dq, w, ps, Vh, cst, O, info, events, po, co, ext,
):  # fmt: skip
    """Samples k0..k1-1 (see the module docstring). Returns (samples done, stop code).

    State carried between calls (arrays, updated in place): q, dq, w, ps = [t, lambda, phi,
    in contact, events], Vh (the input held), cst (the controller's), smem (the sensors'),
    po (the plant's outputs, sim.engine.plant.PO_*), co (the last controller output,
    sim.control.observer.CO_*). kind 2 (a controller of one's own, sim.control.user): one
    sample, whose measured q, lambda and V the caller gives in ext = [q (6), lambda, V (6)]. The
    scratch is allocated here: passing it in costs more per
    call (numba types every argument) than making it.
    """
    n = q.shape[0]
    B = plant_work(n)
    H = plant_work(n)  # the plant's Adams-Bashforth history, evaluated again in this call
    ps[PS_HIST] = min(ps[PS_HIST], 1.0)
    W = controller_work()
    out = controller_out()
    qm = np.empty(n)
    return _run_samples(
        k0, k1, T, nsub, h, P, kind, g, mb, paper_observer, second_order, difference,
        positive_eta, crob, smodel, vpt, cviscous, sp, smem, noise, lower, upper, phi_limit,
        cond_limit, v_limit, D, q, dq, w, ps, Vh, cst, O, info, events, po, co, ext, B, H, W,
        out, qm,
    )  # fmt: skip


@njit(**KERNEL)
def _run_samples(
    k0, k1, T, nsub, h, P, kind, g, mb, paper_observer, second_order, difference, positive_eta,
    crob, smodel, vpt, cviscous, sp, smem, noise, lower, upper, phi_limit, cond_limit, v_limit,
    D, q, dq, w, ps, Vh, cst, O, info, events, po, co, ext, B, H, W, out, qm,
):  # fmt: skip
    """The samples of run_chunk, with the scratch it allocated (B, H, W, out, qm).

    A kernel without numba's reference counting, so that the kernels it inlines
    (observer_step, plant_step and what they inline, sim.model.kernel.INLINED) run without
    it too; run_chunk itself allocates, so it counts references.
    """
    n = q.shape[0]
    # the V-free part of the plant's evaluation at this state, with the parameters in force now
    # (a change applied since the last call acts from this sample's step on); what this sample
    # measures and records (lambda, phi, f_f) is the state as the last step left it
    evaluate_state(ps[0], q, dq, w, P, B)
    for a in range(3):
        B.f_f[a] = po[PO_FF + a]
    code = limits.OK
    k = k0
    while k < k1:
        r = k - k0
        t = k * T
        if kind == 2:  # measured by the caller with the same sensors_measure, V from outside
            for i in range(n):
                qm[i] = ext[i]
            lam_m = ext[n]
        else:
            lam_m = sensors_measure(sp, smem, q, ps[1], noise[r], qm)
        if kind == 2:
            ok = external_step(crob, T, qm, lam_m, D, r, ext[n + 1 :], cst, out, W)
        elif kind == 0:
            ok = observer_step(
                g, paper_observer, second_order, difference, positive_eta, crob, smodel, vpt, T,
                t, qm, lam_m, D, r, cst, out, W,
            )  # fmt: skip
        else:
            ok = model_based_step(mb, crob, cviscous, smodel, vpt, T, qm, lam_m, D, r, cst, out, W)
        if not ok:
            code = limits.SINGULAR
            break
        V = out.V
        finite = math.isfinite(ps[1])
        for i in range(n):
            finite = finite and math.isfinite(V[i]) and math.isfinite(q[i])
        if not finite:
            code = limits.NONFINITE
            break
        if abs(ps[2]) > phi_limit:
            info[1] = abs(ps[2])
            code = limits.PHI
            break
        if out.scalars[S_COND] > cond_limit:
            info[1] = out.scalars[S_COND]
            code = limits.COND
            break
        for i in range(n):
            if q[i] < lower[i] or q[i] > upper[i]:
                info[1], info[2] = i + 1, q[i]
                code = limits.LIMITS
        if code != limits.OK:
            break
        for i in range(n):
            if abs(V[i]) > v_limit and code == limits.OK:
                info[1], info[2] = i + 1, V[i]
                code = limits.SATURATED
        if code != limits.OK:
            break
        # --- the row of sample k
        eta = out.scalars[S_ETA]
        eps = out.eps
        O[r, O_T] = t
        O[r, O_LAMBDA] = out.scalars[S_LAM]
        O[r, O_LAMBDA_D] = out.scalars[S_LAM_D]
        O[r, O_PHI] = ps[2]
        # the angle of dR_n in [0, pi], whichever of +-(eta, eps) the controller uses
        O[r, O_ORIENT] = 2.0 * math.atan2(
            math.sqrt(eps[0] ** 2 + eps[1] ** 2 + eps[2] ** 2), abs(eta)
        )
        O[r, O_DELTA_F] = out.scalars[S_DELTA_F]
        O[r, O_COND] = out.scalars[S_COND]
        O[r, O_ETA] = eta
        for a in range(3):
            O[r, O_P + a] = out.x[a]
            O[r, O_PD + a] = out.x_a[a]
            O[r, O_FF + a] = B.f_f[a]
            for b in range(3):
                O[r, O_DR + 3 * a + b] = out.dR[a, b]
                O[r, O_RN + 3 * a + b] = out.R_n[a, b]
                O[r, O_RD + 3 * a + b] = out.R_d[a, b]
        ex = math.exp(-g.k1 * t) if kind == 0 else 0.0
        for i in range(6):
            O[r, O_DX + i] = out.dx[i]
            O[r, O_Z + i] = out.z[i]
            xd = B.v[i] if i < 3 else B.omega[i - 3]  # true [pdot; omega] (simulation only)
            O[r, O_DXDOT + i] = xd - out.xa_dot[i]  # Delta x dot, Fig. 22
            O[r, O_ZDOT + i] = xd - out.x_hat_dot[i]  # z dot, Fig. 23
            if kind == 0:  # the sliding variables, eqs. (16), (30)-(32)
                O[r, O_S + i] = out.s[i]
                O[r, O_S1 + i] = W.s1[i]
                O[r, O_SD + i] = cst.s0[i] * ex  # s_d = s(0) exp(-k1 t), eq. (30)
                O[r, O_SIGMA + i] = out.sigma[i]  # before its update: what eq. (29) used
            else:  # the baseline has none; a controller of one's own keeps its own
                O[r, O_S + i] = math.nan
                O[r, O_S1 + i] = math.nan
                O[r, O_SD + i] = math.nan
                O[r, O_SIGMA + i] = math.nan
        for i in range(n):
            O[r, O_V + i] = V[i]
            O[r, O_Q + i] = q[i]
            Vh[i] = V[i]
        save_out(out, co)
        # --- the plant holds V for T
        if not plant_step(P, B, H, q, dq, w, ps, V, nsub, h, info, events, True):
            k += 1
            code = limits.CONTACT
            break
        k += 1
    save_outputs(B, po)
    return k, code


def plant_robot_for(settings: Any, robot: A465) -> A465:
    """The A465 the plant simulates: the settings' parameter set (RunSettings.plant).

    `robot` is the one the controller knows (kinematics, D_K^-1 D_n); it is returned itself when
    it already is of that set, so a run on the printed plant has one model.
    """
    plant = getattr(settings, "plant", "printed")
    if robot.parameters.name == plant:
        return robot
    return A465(parameters=plant)


def believed_chain(baseline: ModelBased, plant_robot: A465) -> Chain:
    """The chain the model-based baseline computes with: the parameter set it believes
    ("plant": the plant's own, an exact model) with every link's mass and inertia about its
    centre of mass times mass_scale (the motors' rotor inertias are the data sheet's, kept)."""
    if baseline.model == "plant" or baseline.model == plant_robot.parameters.name:
        chain = Chain(plant_robot)
    else:
        chain = Chain(A465(parameters=baseline.model))
    if baseline.mass_scale != 1.0:
        chain.mass = chain.mass * baseline.mass_scale
        chain.Ic = chain.Ic * baseline.mass_scale
    return chain


def tangent_direction(surface: Any, p: Vector, R: Any) -> Vector:
    """The unit vector of the surface's tangent plane at p along the tool's x axis R[:, 0] (its
    y axis where x is nearly normal): the direction of position_error0."""
    n = surface.normal(p)
    for axis in (R[:, 0], R[:, 1]):
        u = axis - (axis @ n) * n
        if np.linalg.norm(u) > 0.1:
            return np.asarray(u / np.linalg.norm(u), dtype=float)
    raise ValueError("the tool's x and y axes are both nearly normal to the surface")


def initial_configuration(settings: Any, robot: A465) -> Vector:
    """q(0) with the tool on the path start, displaced by the setting position_error0 [m] along
    the surface's tangent (tangent_direction, then projected back onto the true surface: still
    in contact; 0: on the path), at the desired orientation turned by the setting
    orientation_error0 about the surface normal there (0: no initial orientation error; the
    tool tip stays where it is, on the surface). Remark 3.1: Theorem 3.1 is local in y(0)."""
    d0 = settings.task(0.0)
    p0 = settings.surface.project(d0.p)  # on the true surface (exp5: the dish)
    R0 = d0.R
    e0 = float(getattr(settings, "position_error0", 0.0))
    if e0 != 0.0:
        p0 = settings.surface.project(p0 + e0 * tangent_direction(settings.surface, p0, R0))
    theta0 = float(getattr(settings, "orientation_error0", 0.0))
    if theta0 != 0.0:
        R0 = axis_rotation(settings.surface.normal(p0), theta0) @ d0.R
    return robot.ik(p0, R0, np.asarray(settings.q_guess))


def check_controller(name: str) -> str:
    if name not in CONTROLLERS:
        raise ValueError(f"unknown controller {name!r}; choose one of {', '.join(CONTROLLERS)}")
    return name


@dataclass(frozen=True)
class EngineState:
    """Everything the next sample of an Engine depends on besides its settings (copies): the
    plant's q, q̇, friction state and contact flags, the input V held (zero-order hold), the
    controller's integrals and memories (ControllerState: sigma of eq. 31, the observer's x̂ of
    eqs. 23-24, ...), the sensors' filter, delay ring and noise generator, and the last outputs.
    Engine.capture() takes one between two chunks; Engine.restore() puts it in another engine of
    the same settings and controller, whose next sample is then the captured engine's."""

    k: int
    q: Vector
    dq: Vector
    w: Vector
    ps: Vector
    V: Vector
    controller: ControllerState
    sensors: SensorMemory
    po: Vector
    co: Vector
    started: bool
    events: tuple[PlantEvent, ...]


class Engine:
    """The closed loop of one run: plant, sensors, controller and task, compiled together.

    robot: the A465 the controller knows (kinematics, volts per torque; the model-based
    baseline also its dynamics); plant_robot: the one the plant simulates (defaults to robot).
    Raises sim.engine.plant.ContactError if the initial state has no consistent contact force.
    """

    def __init__(
        self,
        settings: Any,
        controller: str | SampledController = "paper",
        robot: A465 | None = None,
        plant_robot: A465 | None = None,
    ) -> None:
        # a controller of one's own (sim.control.user) is an object the engine asks for V at
        # every sample (kind 2); the rest of the loop is the same kernels
        self.external: SampledController | None = None
        if not isinstance(controller, str):
            self.external = controller
            controller = controller.name
        elif is_user_name(controller):
            raise ValueError(
                f"controller {controller!r} is a file of one's own: give the engine its object "
                "(forcelab run --controller FILE.py:Class)"
            )
        self.controller = controller if self.external else check_controller(controller)
        self.robot = robot if robot is not None else A465()
        # by default the plant simulates the settings' parameter set (RunSettings.plant)
        self.plant_robot = (
            plant_robot if plant_robot is not None else plant_robot_for(settings, self.robot)
        )
        self.chain = Chain(self.robot)
        self.plant_chain = self.chain if self.plant_robot is self.robot else Chain(self.plant_robot)
        self.q0 = initial_configuration(settings, self.robot)
        self._kind, self._paper_observer, self._second_order = (
            (2, True, False) if self.external else CONTROLLERS[controller]
        )
        self._ext = np.zeros(13)  # kind 2: [q measured, lambda measured, V] of one sample
        # the model-free controllers get the geometry only; the model-based baseline the whole
        # model it believes (by default the plant's own: exact; see believed_chain)
        self._belief: tuple[str, float] | None = None
        self._crob = self.chain.kinematics()
        self._cviscous = self.chain.viscous
        self._info = np.zeros(3)
        self._events = np.zeros((MAX_EVENTS, 4))
        self.settings = settings
        self._pack(settings)
        self.reset()

    # --- packing the settings for the kernels -----------------------------------------------
    def _sensors(self, settings: Any) -> Sensors:
        sensors = getattr(settings, "sensors", None)
        return Sensors() if sensors is None else sensors

    def _pack(self, s: Any) -> None:
        pc = self.plant_chain
        self._P = PlantParams(
            chain=pc.params(), k_volt=pc.k_volt, viscous=pc.viscous,
            surface=s.surface.params(), friction=s.friction.params(),
            joint=s.joint_friction.params(), perturbation=s.perturbation.params(),
            alpha=float(s.alpha), beta=float(s.beta),
            unilateral=getattr(s, "contact", "bilateral") == "unilateral",
            ab2=getattr(s, "integrator", "rk4") == "ab2",
        )  # fmt: skip
        self._g = s.gains.params()
        baseline = getattr(s, "model_based", MODEL_BASED)
        self._mb = baseline.params()
        if self._kind == 1 and self._belief != (baseline.model, baseline.mass_scale):
            self._believed = believed_chain(baseline, self.plant_robot)
            self._crob = self._believed.params()
            self._cviscous = self._believed.viscous
            self._belief = (baseline.model, baseline.mass_scale)
        self._smodel = s.surface_model.params()
        # sim.control.observer's VELOCITIES and HEMISPHERES (restart fields: fixed for a run)
        self._difference = getattr(s, "velocity", "observer") == "difference"
        self._positive_eta = getattr(s, "quaternion_hemisphere", "positive") == "positive"
        self._sp = self._sensors(s).params(s.T)
        self._nsub = substeps(s.T, s.max_step)
        self._h = s.T / self._nsub

    # --- the run -----------------------------------------------------------------------------
    def reset(self) -> None:
        """Back to t = 0 on the path start with the current settings, every memory cleared."""
        s = self.settings
        self.k = 0
        self.q = self.q0.copy()
        self.dq = np.zeros(6)
        self.w = np.zeros(3)
        self.w[: s.friction.state_size] = s.friction.initial_state()
        self._ps = plant_status()  # t, lambda, phi, in contact, events, history (PS_*)
        self._cst: ControllerState = controller_state(self.q0)
        #: V held before the first sample and sigma(0) of eq. (31) (sim.engine.initial)
        ctrl = None if self.external else self._python_controller()
        self.initial = initial_state(s, self.plant_robot, ctrl, self.q0)
        self._cst.sigma[:] = self.initial.sigma_array
        self._smem = self._sensors(s).start()
        self._desired: tuple[Any, float, int, Vector] | None = None
        self.events: list[PlantEvent] = []
        self._started = False
        self._V = self.initial.V_array.copy()  # the input held before the first sample
        self._po = np.zeros(PO_WIDTH)  # the plant's outputs now
        self._co = np.zeros(CO_WIDTH)  # the last controller output
        B = plant_work(6)
        ok = plant_step(
            self._P, B, B, self.q, self.dq, self.w, self._ps, self._V, 0, 0.0, self._info,
            self._events, False,
        )  # fmt: skip
        if not ok:
            raise ContactError(self._info[0], self._info[1], self._info[2])
        save_outputs(B, self._po)
        # a controller of one's own is reset at the first advance (a failure of its reset is
        # then a failure of the run, with the run in place)
        self._external_pending = self.external is not None

    def controller_setup(self, s: Any) -> ControllerSetup:
        """What a controller of one's own is told at a reset or a change (sim.control.user)."""
        return ControllerSetup(
            T=float(s.T), gains=s.gains, surface_model=s.surface_model,
            volt_per_torque=tuple(float(v) for v in self.chain.volt_per_torque),
            robot=self.robot.parameters.name,
        )  # fmt: skip

    def _python_controller(self) -> Controller:
        """The engine's controller as a sim.control.controller object, fresh (the start of
        sim.engine.initial steps it once at t = 0, same kernels as the engine)."""
        s = self.settings
        if self._kind == 1:
            mb = getattr(s, "model_based", MODEL_BASED)
            return ModelBasedController(
                self.plant_robot,
                s.surface_model,
                s.T,
                mb.kx,
                mb.kv,
                mb.k_f,
                mb.k_i,
                mb.k_xi,
                believed=self._believed,
            )
        return ForceControlObserver(
            self.robot, s.surface_model, s.gains, s.T, self.chain.volt_per_torque,
            observer="paper" if self._paper_observer else "ref10",
            orientation="second_order" if self._second_order else "first_order",
            velocity="difference" if self._difference else "observer",
            hemisphere="positive" if self._positive_eta else "free",
        )  # fmt: skip

    @property
    def t(self) -> float:
        """The time of the next sample [s]."""
        return self.k * self.settings.T

    def desired(self, k0: int, k1: int) -> Vector:
        """Desired values of samples k0..k1-1 (t = k T), D_WIDTH columns, kept per block."""
        task, T = self.settings.task, self.settings.T
        cache = self._desired
        if cache is not None:
            c_task, c_T, b0, block = cache
            if c_task is task and c_T == T and b0 <= k0 and k1 <= b0 + len(block):
                return block[k0 - b0 : k1 - b0]
        n = k1 - k0
        if n >= DESIRED_BLOCK:  # a long chunk (headless runs): no need to keep it
            return task.desired(np.arange(k0, k1, dtype=float) * T)
        b1 = max(k0 + DESIRED_BLOCK, k1)
        block = task.desired(np.arange(k0, b1, dtype=float) * T)
        self._desired = (task, T, k0, block)
        return block[:n]

    def advance(self, n: int, recorder: Recorder) -> int:
        """n more samples into recorder (grown when full); returns the samples done.

        Raises DivergenceError (sim.engine.limits) at the first sample that fails a check,
        with the samples before it recorded; a contact error in the plant records its sample.
        """
        done = 0
        while done < n:
            k0 = self.k
            k1 = k0 + n - done
            if self.external is not None:
                k1 = k0 + 1  # one sample per call: V comes from outside
                if self._external_pending:
                    self._external_pending = False
                    self._start_external()
                self._ask_external(k0)
            D = self.desired(k0, k1)
            noise = (  # kind 2: drawn and used in _ask_external
                self._ext[:1]
                if self.external
                else self._sensors(self.settings).noise(self._smem, k1 - k0)
            )
            O = recorder.reserve(k1 - k0)  # the engine writes the rows in place
            self._ps[4] = 0.0
            k_end, code = run_chunk(
                k0, k1, self.settings.T, self._nsub, self._h, self._P, self._kind,
                self._g, self._mb, self._paper_observer, self._second_order, self._difference,
                self._positive_eta, self._crob,
                self._smodel, self.chain.volt_per_torque, self._cviscous, self._sp,
                self._smem.state, noise, self.plant_chain.lower, self.plant_chain.upper,
                limits.PHI_LIMIT, limits.COND_LIMIT, limits.V_LIMIT, D, self.q, self.dq,
                self.w, self._ps, self._V, self._cst, O, self._info, self._events, self._po,
                self._co, self._ext,
            )  # fmt: skip
            k_end, code = int(k_end), int(code)
            self._log_events()
            recorder.k += k_end - k0
            if k_end > k0:
                self._started = True
            if code != limits.OK:
                t_stop = (
                    (k_end - 1) * self.settings.T
                    if code == limits.CONTACT
                    else k_end * self.settings.T
                )
                self.k = k_end - 1 if code == limits.CONTACT else k_end
                raise DivergenceError(t_stop, limits.reason(code, self._info))
            self.k = k_end
            done += k_end - k0
        return done

    def _start_external(self) -> None:
        s = self.settings
        held = self.initial.V_array if getattr(s, "start", "zero") == "rest" else None
        assert self.external is not None
        self.external.start(self.controller_setup(s), self.q0, held, self.desired(0, 1)[0])

    def _ask_external(self, k: int) -> None:
        """Sample k of a controller of one's own: the sensors measure (the loop's own
        sensors_measure, its noise drawn as run_chunk's), the controller gives V; both go to
        run_chunk in self._ext. ControllerFailed (sim.control.user) propagates."""
        s = self.settings
        noise = self._sensors(s).noise(self._smem, 1)
        qm = self._ext[:6]
        lam_m = sensors_measure(self._sp, self._smem.state, self.q, self._ps[1], noise[0], qm)
        self._ext[6] = lam_m
        assert self.external is not None
        V = self.external.sample(k * s.T, qm.copy(), float(lam_m), self.desired(k, k + 1)[0])
        self._ext[7:13] = V

    def _log_events(self) -> None:
        for m in range(min(int(self._ps[4]), MAX_EVENTS)):
            t, kind, lam, phi = self._events[m]
            self.events.append(
                PlantEvent(float(t), "lift_off" if kind == 1.0 else "touch_down", lam, phi)
            )

    # --- changes between two samples ----------------------------------------------------------
    def apply(self, new: Any) -> tuple[str, ...]:
        """Take a whole new settings object; what changed acts from the next sample on.

        Returns the names of the fields that changed. Raises RestartNeeded (nothing changed)
        for T, the task, q_guess, the plant's parameter set and the start.
        """
        old = self.settings
        for name in RESTART_FIELDS:
            a, b = getattr(old, name, None), getattr(new, name, None)
            if not (a is b or a == b):
                raise RestartNeeded(name)
        changed = tuple(f for f in LIVE_FIELDS if getattr(old, f, None) != getattr(new, f, None))
        if type(new.friction) is not type(old.friction):
            self.w[:] = 0.0
            self.w[: new.friction.state_size] = new.friction.initial_state()
        if "sensors" in changed:
            self._smem = self._sensors(new).resume(self._smem, self._sensors(old))
        self.settings = new
        self._pack(new)
        if (
            self.external is not None
            and not self._external_pending
            and ("gains" in changed or "surface_model" in changed)
        ):
            self.external.update(self.controller_setup(new))
        return changed

    # --- reading the state ----------------------------------------------------------------------
    def plant_state(self) -> ContactState:
        """The plant's state now (copies): at t = k T, what the next sample measures."""
        return state_from(self.t, self.q, self.dq, self._po, self._ps[3] != 0.0)

    def output(self) -> ControllerOutput | None:
        """The controller's output of the last sample (copies), None before the first."""
        return output_from(self._co) if self._started else None

    @property
    def gains(self) -> Any:
        return self.settings.gains

    # --- the state between two samples (a lecture's branch, app.lab.live) -------------------
    def capture(self) -> EngineState:
        """The state the next sample starts from (deep copies: this engine may go on)."""
        return EngineState(
            k=self.k, q=self.q.copy(), dq=self.dq.copy(), w=self.w.copy(), ps=self._ps.copy(),
            V=self._V.copy(), controller=ControllerState(*(a.copy() for a in self._cst)),
            sensors=SensorMemory(self._smem.state.copy(), copy.deepcopy(self._smem.rng)),
            po=self._po.copy(), co=self._co.copy(), started=self._started,
            events=tuple(self.events),
        )  # fmt: skip

    def restore(self, state: EngineState) -> None:
        """Go on from `state` (taken from an engine of the same settings and controller): the
        next sample is the one the captured engine would have computed next."""
        if len(state.controller.sigma) != len(self._cst.sigma):
            raise ValueError("the state is of another controller")
        self.k = int(state.k)
        for mine, theirs in (
            (self.q, state.q), (self.dq, state.dq), (self.w, state.w), (self._ps, state.ps),
            (self._V, state.V), (self._po, state.po), (self._co, state.co),
        ):  # fmt: skip
            mine[:] = theirs
        for mine, theirs in zip(self._cst, state.controller, strict=True):
            mine[...] = theirs
        self._smem = SensorMemory(state.sensors.state.copy(), copy.deepcopy(state.sensors.rng))
        self._started = state.started
        self.events = list(state.events)
        self._desired = None


def events_of(engine: Engine) -> list[Event]:
    """The plant's contact events as trace events."""
    return [Event(e.t, e.kind, {"lambda": e.lam, "phi": e.phi}) for e in engine.events]
