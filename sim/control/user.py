"""A controller of one's own: what it may read each sample, what it returns, how a run drives it.

A student writes a class that derives from `UserController`:

    class Mine(UserController):
        def reset(self, setup, first, V_hold):   # a new run at t = 0
            self.T = setup.T
        def step(self, inputs):                  # every sample, t = k T
            e = np.concatenate((inputs.p - inputs.p_d, np.zeros(3)))
            return -0.5 * np.linalg.solve(inputs.J, e)    # six voltages [V]

What it may read is what the paper's controller reads (Section 3, Section 6: "for
implementation only the constraint equation and the manipulator Jacobian are necessary"):

* each sample, a frozen `ControllerInputs`: the sampled joint angles q, the measured contact
  force lam, the surface model's phi and J_phix at the measured position, the kinematics
  (p and R of fk(q), the geometric Jacobian J, and fk / jacobian as functions), T and t, and
  the desired values p_d, dp_d, R_d, omega_d, domega_d, lam_d, dlam_d;
* at a reset, a `ControllerSetup`: T, the gains of the lab's sliders (its own to use or
  ignore), the surface model, the motors' D_K^-1 D_n (Section 4's volts per torque), and the
  inputs of the arm held at rest at t = 0 with the holding voltage V_hold (sim.engine.initial).

It returns six motor voltages. Nothing else of the robot is there: reading H, C, g or q dot
(or anything not listed) raises `RefusedReading` naming what may be read.

`LocalController` turns one raw sample of the loop (t, q, lam, the desired row) into
ControllerInputs and checks the answer; the engine (sim.engine.loop, a controller "kind" 2)
calls any object with its methods (`SampledController`): a LocalController in this process,
or app.controllers' sandbox, which runs a LocalController in a process of its own.
"""

from __future__ import annotations

import hashlib
import importlib.util
import re
import sys
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar, Protocol

import numpy as np
from numpy.typing import NDArray

from sim.control.gains import Gains
from sim.model.robot import A465, RobotKinematics
from sim.model.surfaces import Surface
from sim.model.trajectory import D_DLAM, D_DOMEGA, D_DP, D_LAM, D_OMEGA, D_P, D_R

Vector = NDArray[np.float64]

#: The name a run gives a controller of one's own: user:<file>:<Class>@<hash of its source>.
USER_PREFIX = "user:"
#: Such a name in full (what a setting, a timeline or a bundle may hold): a file name of
#: letters, digits, ".", "_", "-", a Python class name, the first 12 hex digits of a sha256.
USER_NAME = r"user:[A-Za-z0-9._-]{1,100}\.py:[A-Za-z_][A-Za-z0-9_]{0,99}@[0-9a-f]{12}"

#: What a controller may read each sample (ControllerInputs' fields, in the paper's notation).
READINGS: dict[str, str] = {
    "t": "the sample time t = k T [s]",
    "T": "the sampling time [s]",
    "q": "the joint angles as the encoders sampled them, (6,) [rad]",
    "lam": "the contact force lambda as the force sensor measured it [N]",
    "p": "the tool position of fk(q), (3,) [m]",
    "R": "the tool orientation 0R_n of fk(q), (3, 3)",
    "J": "the geometric Jacobian J(q), (6, 6), rows [linear; angular]",
    "phi": "phi(p) of the surface model the controller is given [m], eq. (5)",
    "J_phix": "J_phix(p) = [grad phi, 0, 0, 0], (6,), eq. (6)",
    "p_d": "the desired position, (3,) [m]",
    "dp_d": "the desired velocity, (3,) [m/s]",
    "R_d": "the desired orientation 0R_d, (3, 3)",
    "omega_d": "the desired angular velocity, (3,) [rad/s]",
    "domega_d": "its derivative, (3,) [rad/s^2]",
    "lam_d": "the desired contact force lambda_d [N]",
    "dlam_d": "its derivative [N/s]",
    "fk": "fk(q) -> 0T_n, 4x4: the direct kinematics at any q",
    "jacobian": "jacobian(q) -> J(q), 6x6: the geometric Jacobian at any q",
    "surface": "the surface model: surface.phi(p), surface.J_phix(p), surface.gradient(p)",
}
#: Readings a model-free controller must not have, with why (the refusal names them).
REFUSED: dict[str, str] = {
    "H": "the inertia matrix H(q) of eq. (1)",
    "M": "the inertia matrix H(q) of eq. (1)",
    "C": "the Coriolis matrix C(q, q dot) of eq. (1)",
    "g": "the gravity torques g(q) of eq. (1)",
    "gravity": "the gravity torques g(q) of eq. (1)",
    "dq": "the joint velocities q dot (no velocity is measured: the observer of eqs. 23-24 "
    "estimates them)",
    "qdot": "the joint velocities q dot (the observer of eqs. 23-24 estimates them)",
    "q_dot": "the joint velocities q dot (the observer of eqs. 23-24 estimates them)",
    "friction": "the friction of eqs. (50)-(51)",
    "robot": "the robot's dynamic model",
    "plant": "the simulated plant",
}


class RefusedReading(AttributeError):
    """A controller asked for something it may not read (H, C, g, q dot, ...)."""

    def __init__(self, name: str) -> None:
        why = REFUSED.get(name)
        head = (
            f"a controller of one's own may not read {name!r}, {why}: the paper's controller is "
            "model-free"
            if why
            else f"ControllerInputs has no {name!r}"
        )
        super().__init__(f"{head}. It may read: {', '.join(READINGS)}")
        self.name = name


class ControllerFailed(RuntimeError):
    """A controller of one's own raised, returned no six finite voltages, ran out of its time
    or memory, or its process ended. `detail` is the traceback or the reason, as text."""

    def __init__(self, t: float, reason: str, detail: str = "") -> None:
        super().__init__(f"your controller failed at t = {t:.4f} s: {reason}")
        self.t = t
        self.reason = reason
        self.detail = detail


class _Kinematics:
    """fk and jacobian of the A465 only (RobotKinematics); nothing of its dynamics."""

    __slots__ = ("_k",)

    def __init__(self, kin: RobotKinematics) -> None:
        object.__setattr__(self, "_k", kin)

    def fk(self, q: Vector) -> Vector:
        return np.asarray(self._k.fk(np.asarray(q, dtype=float)), dtype=float)

    def jacobian(self, q: Vector) -> Vector:
        return np.asarray(self._k.jacobian(np.asarray(q, dtype=float)), dtype=float)

    def __getattr__(self, name: str) -> Any:
        raise RefusedReading(name)


def _frozen(a: Any) -> Vector:
    out = np.array(a, dtype=float)
    out.setflags(write=False)
    return out


@dataclass(frozen=True, slots=True)
class ControllerInputs:
    """Everything a controller may read at one sample (READINGS); read-only arrays."""

    t: float
    T: float
    q: Vector
    lam: float
    p: Vector
    R: Vector
    J: Vector
    phi: float
    J_phix: Vector
    p_d: Vector
    dp_d: Vector
    R_d: Vector
    omega_d: Vector
    domega_d: Vector
    lam_d: float
    dlam_d: float
    fk: Callable[[Vector], Vector]
    jacobian: Callable[[Vector], Vector]
    surface: Surface

    def __getattr__(self, name: str) -> Any:  # only for names that are not fields
        raise RefusedReading(name)


@dataclass(frozen=True)
class ControllerSetup:
    """What a controller is told at a reset (picklable: it crosses to the sandbox's process).

    gains: the lab's sliders (sim.control.gains.Gains), the controller's to use or ignore;
    volt_per_torque: D_K^-1 D_n of the motors (Section 4), (6,) [V/(N m)]; robot: the A465
    parameter set whose kinematics fk and J are (the kinematics are the same in every set).
    """

    T: float
    gains: Gains
    surface_model: Surface
    volt_per_torque: tuple[float, ...]
    robot: str = "printed"

    def __getattr__(self, name: str) -> Any:
        raise RefusedReading(name)


class UserController:
    """The base class of a controller of one's own: override reset and step."""

    #: Shown in the lab's list and in a run's name (default: the class name).
    title: ClassVar[str] = ""

    def reset(self, setup: ControllerSetup, first: ControllerInputs, V_hold: Vector | None) -> None:
        """A new run at t = 0: clear every integral. `first` is what the sensors read of the
        arm held at rest before the run (lam = lambda_d(0)); V_hold is the input the plant
        holds before the first sample (start = "rest", sim.engine.initial), None when the run
        starts from V = 0 (start = "zero"). setup is also in self.setup."""

    def step(self, inputs: ControllerInputs) -> Any:
        """The six motor voltages of this sample [V], eq. (40) in the paper's controller."""
        raise NotImplementedError("a controller of one's own must define step(inputs)")

    def update(self, setup: ControllerSetup) -> None:
        """The gains or the surface model changed during the run (from the next sample on).
        The default keeps the new setup in self.setup, where reset put it."""
        self.setup = setup


class SampledController(Protocol):
    """What the engine drives (sim.engine.loop, kind 2): a LocalController or a sandbox."""

    name: str

    def start(
        self, setup: ControllerSetup, q0: Vector, V_hold: Vector | None, D0: Vector
    ) -> None: ...

    def sample(self, t: float, q: Vector, lam: float, D: Vector) -> Vector: ...

    def update(self, setup: ControllerSetup) -> None: ...


class LocalController:
    """A UserController driven in this process: raw samples in, checked voltages out.

    Every exception of the student's code becomes ControllerFailed with its traceback."""

    def __init__(self, controller: UserController, name: str) -> None:
        self.controller = controller
        self.name = name
        self._setup: ControllerSetup | None = None
        self._kin: _Kinematics | None = None
        self._robot = ""

    def inputs(self, t: float, q: Vector, lam: float, D: Vector) -> ControllerInputs:
        """ControllerInputs of one sample: D is the desired row (sim.model.trajectory D_*)."""
        setup, kin = self._setup, self._kin
        assert setup is not None and kin is not None, "start() first"
        q = _frozen(q)
        pose = kin.fk(q)
        p = pose[:3, 3]
        sm = setup.surface_model
        D = np.asarray(D, dtype=float)
        return ControllerInputs(
            t=float(t), T=setup.T, q=q, lam=float(lam), p=_frozen(p), R=_frozen(pose[:3, :3]),
            J=_frozen(kin.jacobian(q)), phi=float(sm.phi(p)), J_phix=_frozen(sm.J_phix(p)),
            p_d=_frozen(D[D_P : D_P + 3]), dp_d=_frozen(D[D_DP : D_DP + 3]),
            R_d=_frozen(D[D_R : D_R + 9].reshape(3, 3)),
            omega_d=_frozen(D[D_OMEGA : D_OMEGA + 3]),
            domega_d=_frozen(D[D_DOMEGA : D_DOMEGA + 3]), lam_d=float(D[D_LAM]),
            dlam_d=float(D[D_DLAM]), fk=kin.fk, jacobian=kin.jacobian, surface=sm,
        )  # fmt: skip

    def prepare(self, robot: str) -> None:
        """Build the kinematics of that parameter set (outside the student's time budget)."""
        if self._kin is None or self._robot != robot:
            kin = _Kinematics(RobotKinematics(A465(parameters=robot)))
            kin.jacobian(np.zeros(6))  # the first call loads compiled code
            kin.fk(np.zeros(6))
            self._kin, self._robot = kin, robot

    def start(self, setup: ControllerSetup, q0: Vector, V_hold: Vector | None, D0: Vector) -> None:
        self.reset(setup, self.begin(setup, q0, D0), V_hold)

    def begin(self, setup: ControllerSetup, q0: Vector, D0: Vector) -> ControllerInputs:
        """The first sample's inputs: the lab's own code (kinematics, the surface model, whose
        compiled kernels load on their first call), kept out of the student's time budget."""
        self._setup = setup
        self.prepare(setup.robot)
        return self.inputs(0.0, q0, float(np.asarray(D0)[D_LAM]), D0)

    def reset(self, setup: ControllerSetup, first: ControllerInputs, V_hold: Vector | None) -> None:
        """The student's reset() with the first sample's inputs (begin)."""
        V = None if V_hold is None else _frozen(V_hold)
        self._call(0.0, "reset", lambda: self._reset(setup, first, V))

    def _reset(self, setup: ControllerSetup, first: ControllerInputs, V: Vector | None) -> None:
        self.controller.setup = setup
        self.controller.reset(setup, first, V)

    def update(self, setup: ControllerSetup) -> None:
        self._setup = setup
        self._call(-1.0, "update", lambda: self.controller.update(setup))

    def sample(self, t: float, q: Vector, lam: float, D: Vector) -> Vector:
        inputs = self.inputs(t, q, lam, D)
        V = self._call(t, "step", lambda: self.controller.step(inputs))
        return check_voltages(t, V)

    def _call(self, t: float, what: str, f: Callable[[], Any]) -> Any:
        try:
            return f()
        except ControllerFailed:
            raise
        except (Exception, SystemExit) as exc:  # the student's code: what it raises ends its run
            raise ControllerFailed(
                t, f"{what}() raised {type(exc).__name__}: {exc}", student_traceback(exc)
            ) from exc


def check_voltages(t: float, V: Any) -> Vector:
    """V as six floats, or ControllerFailed naming what came back (a NaN is the loop's to
    report: the engine's checks end the run with 'non-finite')."""
    try:
        out = np.asarray(V, dtype=float).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise ControllerFailed(
            t, f"step() returned {type(V).__name__}, not six voltages", str(exc)
        ) from exc
    if out.shape != (6,):
        raise ControllerFailed(t, f"step() returned {out.size} numbers, not six voltages")
    return out


#: Frames of the project's own code are left out of a student's traceback.
_OWN_CODE = tuple(str(Path(__file__).resolve().parents[2] / d) + "/" for d in ("sim", "app"))


def student_traceback(exc: BaseException) -> str:
    """The traceback of exc without the frames of ForceLab itself (what the student wrote,
    and the libraries it called)."""
    frames = [f for f in traceback.extract_tb(exc.__traceback__) if not f[0].startswith(_OWN_CODE)]
    lines = traceback.format_list(frames) + traceback.format_exception_only(type(exc), exc)
    return "Traceback (most recent call last):\n" + "".join(lines)


# --- loading a student's file -----------------------------------------------------------------
@dataclass(frozen=True)
class ControllerSource:
    """A controller in a file: path, class name, and the sha256 of the file's text."""

    path: Path
    cls: str
    sha256: str

    @property
    def name(self) -> str:
        """user:<file>:<Class>@<first 12 hex digits of the hash>: the run's controller name."""
        return f"{USER_PREFIX}{self.path.name}:{self.cls}@{self.sha256[:12]}"


def parse_spec(spec: str) -> tuple[Path, str]:
    """'path/to/mine.py:Mine' -> (path, 'Mine'); ValueError naming the form otherwise."""
    path, sep, cls = spec.rpartition(":")
    if not sep or not path or not cls.isidentifier():
        raise ValueError(f"a controller is given as FILE.py:Class, got {spec!r}")
    return Path(path), cls


def source_of(path: Path, cls: str) -> ControllerSource:
    """The ControllerSource of a file (OSError if it cannot be read)."""
    data = Path(path).read_bytes()
    return ControllerSource(Path(path).resolve(), cls, hashlib.sha256(data).hexdigest())


def load_controller(source: ControllerSource) -> UserController:
    """Run the file as a module and make an instance of its class (ControllerFailed with the
    traceback if that raises, or if the class is missing or not a UserController)."""
    name = f"forcelab_user_{source.sha256[:12]}"
    try:
        spec = importlib.util.spec_from_file_location(name, source.path)
        assert spec is not None and spec.loader is not None
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        spec.loader.exec_module(module)
    except (Exception, SystemExit) as exc:
        raise ControllerFailed(
            0.0, f"loading {source.path.name} raised {type(exc).__name__}: {exc}",
            student_traceback(exc),
        ) from exc  # fmt: skip
    cls = getattr(module, source.cls, None)
    if not (isinstance(cls, type) and issubclass(cls, UserController)):
        found = sorted(
            k for k, v in vars(module).items()
            if isinstance(v, type) and issubclass(v, UserController) and v is not UserController
        )  # fmt: skip
        raise ControllerFailed(
            0.0,
            f"{source.path.name} has no UserController class {source.cls!r}"
            + (f" (it has {', '.join(found)})" if found else ""),
        )
    try:
        return cls()
    except (Exception, SystemExit) as exc:
        raise ControllerFailed(
            0.0, f"{source.cls}() raised {type(exc).__name__}: {exc}", student_traceback(exc)
        ) from exc


def controllers_in(path: Path) -> list[str]:
    """The UserController classes a file defines, by reading it (no code of it runs): the names
    of top-level classes whose bases name UserController."""
    import ast

    try:
        tree = ast.parse(Path(path).read_text(encoding="utf-8"))
    except (OSError, SyntaxError, UnicodeDecodeError, ValueError):
        return []
    out = []
    for node in tree.body:
        if isinstance(node, ast.ClassDef):
            for base in node.bases:
                text = ast.unparse(base)
                if text.split(".")[-1] == "UserController":
                    out.append(node.name)
    return out


def is_user_name(name: str) -> bool:
    """A controller of one's own's run name (USER_NAME), not a built-in controller's."""
    return isinstance(name, str) and re.fullmatch(USER_NAME, name) is not None


__all__ = [
    "READINGS",
    "USER_PREFIX",
    "ControllerFailed",
    "ControllerInputs",
    "ControllerSetup",
    "ControllerSource",
    "LocalController",
    "RefusedReading",
    "SampledController",
    "UserController",
    "check_voltages",
    "load_controller",
    "parse_spec",
    "source_of",
]
