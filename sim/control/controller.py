"""The controllers a run can use, one sample at a time from Python: the paper's
control-observer of Section 3 (sim.control.observer, eqs. 12-45) and the model-based baseline
(sim.control.baselines). Both call the kernels the compiled loop (sim.engine.loop) calls.

The model-free controller is given the robot's kinematics only (RobotKinematics; the kernel
gets the chain's geometry with its masses zeroed): it never reads joint velocities, H, C, g or
the friction.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from sim.control.baselines import BASELINE_MODELS, ModelBased, ModelBasedParams, model_based_step
from sim.control.gains import (
    GAIN_EQUATIONS,
    GAIN_MAX,
    MAY_BE_ZERO,
    GainError,
    GainParams,
    Gains,
)
from sim.control.observer import (
    CO_DX,
    CO_EPS,
    CO_RD,
    CO_RN,
    CO_S,
    CO_SC,
    CO_SIGMA,
    CO_SO,
    CO_V,
    CO_X,
    CO_XA,
    CO_XAD,
    CO_XHAT,
    CO_XHD,
    CO_Z,
    HEMISPHERES,
    OBSERVERS,
    ORIENTATIONS,
    S_COND,
    S_DELTA_F,
    S_ETA,
    S_LAM,
    S_LAM_D,
    VELOCITIES,
    controller_out,
    controller_state,
    controller_work,
    observer_step,
)
from sim.control.quaternion import quaternion_angle, quaternion_from_rotation, rotation_angle
from sim.engine.dynamics import Chain
from sim.model.robot import A465, RobotKinematics
from sim.model.surfaces import Surface
from sim.model.trajectory import D_DLAM, D_DOMEGA, D_DP, D_LAM, D_OMEGA, D_P, D_R, D_WIDTH, Desired

Vector = NDArray[np.float64]
Matrix = NDArray[np.float64]

CONTROLLER_NAMES = ("paper", "ref10", "quat2", "model_based")

__all__ = [
    "CONTROLLER_NAMES",
    "BASELINE_MODELS",
    "GAIN_EQUATIONS",
    "HEMISPHERES",
    "VELOCITIES",
    "GAIN_MAX",
    "MAY_BE_ZERO",
    "Controller",
    "ControllerOutput",
    "ForceControlObserver",
    "GainError",
    "GainParams",
    "Gains",
    "ModelBased",
    "ModelBasedController",
    "quaternion_angle",
    "quaternion_from_rotation",
    "rotation_angle",
]


@dataclass(frozen=True)
class ControllerOutput:
    """What one sample computed: the input and the signals the paper plots (copies)."""

    V: Vector  # input voltages [V]
    x: Vector  # [p; phi_o]
    x_a: Vector  # auxiliary trajectory, eq. (44)
    x_hat: Vector  # observer estimate, eq. (23)
    dx: Vector  # Delta x = x - x_a, eq. (12)
    z: Vector  # observation error, eq. (13)
    x_hat_dot: Vector  # eq. (24)
    xa_dot: Vector
    s: Vector  # sliding variable, eq. (16)
    sigma: Vector  # eq. (31)
    s_o: Vector  # eq. (39)
    delta_F: float  # eq. (17)
    lam: float  # measured lambda
    lam_d: float
    R_n: Matrix
    R_d: Matrix
    eta: float  # scalar part of the quaternion of dR_n
    eps: Vector  # vector part, eq. (44)
    cond_J: float  # condition number of J (Assumption 2.1)


def output_from(co: Vector) -> ControllerOutput:
    """A ControllerOutput from a ControllerOut saved flat (sim.control.observer.save_out)."""

    def v(at: int, n: int) -> Vector:
        return np.array(co[at : at + n])

    return ControllerOutput(
        V=v(CO_V, 6), x=v(CO_X, 6), x_a=v(CO_XA, 6), x_hat=v(CO_XHAT, 6), dx=v(CO_DX, 6),
        z=v(CO_Z, 6), x_hat_dot=v(CO_XHD, 6), xa_dot=v(CO_XAD, 6), s=v(CO_S, 6),
        sigma=v(CO_SIGMA, 6), s_o=v(CO_SO, 6), delta_F=float(co[CO_SC + S_DELTA_F]),
        lam=float(co[CO_SC + S_LAM]), lam_d=float(co[CO_SC + S_LAM_D]),
        R_n=v(CO_RN, 9).reshape(3, 3), R_d=v(CO_RD, 9).reshape(3, 3),
        eta=float(co[CO_SC + S_ETA]), eps=v(CO_EPS, 3), cond_J=float(co[CO_SC + S_COND]),
    )  # fmt: skip


def output_of(out: Any) -> ControllerOutput:
    """Copies of a kernel's ControllerOut."""
    sc = out.scalars
    return ControllerOutput(
        V=out.V.copy(), x=out.x.copy(), x_a=out.x_a.copy(), x_hat=out.x_hat.copy(),
        dx=out.dx.copy(), z=out.z.copy(), x_hat_dot=out.x_hat_dot.copy(),
        xa_dot=out.xa_dot.copy(), s=out.s.copy(), sigma=out.sigma.copy(), s_o=out.s_o.copy(),
        delta_F=float(sc[S_DELTA_F]), lam=float(sc[S_LAM]), lam_d=float(sc[S_LAM_D]),
        R_n=out.R_n.copy(), R_d=out.R_d.copy(), eta=float(sc[S_ETA]), eps=out.eps.copy(),
        cond_J=float(sc[S_COND]),
    )  # fmt: skip


def pack_desired(d: Desired) -> Vector:
    """One Desired as a 1-row block in the layout of sim.model.trajectory (D_*)."""
    D = np.zeros((1, D_WIDTH))
    D[0, D_P : D_P + 3] = d.p
    D[0, D_DP : D_DP + 3] = d.dp
    D[0, D_R : D_R + 9] = np.asarray(d.R, dtype=float).ravel()
    D[0, D_OMEGA : D_OMEGA + 3] = d.omega
    D[0, D_DOMEGA : D_DOMEGA + 3] = d.domega
    D[0, D_LAM] = d.lam
    D[0, D_DLAM] = d.dlam
    return D


def _robot_of(kinematics: Any) -> A465:
    if isinstance(kinematics, A465):
        return kinematics
    if isinstance(kinematics, RobotKinematics):
        return kinematics._robot
    raise TypeError(f"kinematics must be an A465 or RobotKinematics, got {type(kinematics)}")


class SingularJacobian(np.linalg.LinAlgError):
    """J(q) is singular: eq. (40) cannot be solved for V."""


class Controller(ABC):
    """A controller sampled at T: step(t, q, lambda, desired) -> voltages."""

    name: ClassVar[str]
    gains: Gains

    def __init__(self, surface_model: Surface, T: float) -> None:
        if not T > 0.0:
            raise ValueError(f"sampling time T must be positive, got {T}")
        self.surface_model = surface_model
        self.T = float(T)
        self._out = controller_out()
        self._work = controller_work()
        self.reset()

    def set_gains(self, gains: Gains) -> None:
        """New gains from the next sample on; integral states are kept."""
        self.gains = gains

    def set_surface_model(self, surface: Surface) -> None:
        """The constraint model (phi, J_phix) the controller uses from the next sample on."""
        self.surface_model = surface

    def reset(self, sigma0: Vector | tuple[float, ...] | None = None) -> None:
        """Clear every integral and memory (the next step is a new t = 0); sigma0: sigma(0) of
        eq. (31) where the controller has one (the holding start, sim.engine.initial)."""
        self._state = controller_state()
        if sigma0 is not None:
            self._state.sigma[:] = np.asarray(sigma0, dtype=float)  # eq. (31) at t = 0

    def step(self, t: float, q: Vector, lam: float, desired: Desired) -> ControllerOutput:
        """Compute V at sample time t from the measured q and lambda."""
        q = np.ascontiguousarray(q, dtype=float)
        if not self._kernel(float(t), q, float(lam), pack_desired(desired)):
            raise SingularJacobian(f"J(q) is singular at t = {t:.6f} s")
        return output_of(self._out)

    @abstractmethod
    def _kernel(self, t: float, q: Vector, lam: float, D: Vector) -> bool: ...


class ForceControlObserver(Controller):
    """The control-observer of Section 3 with the control law in voltages of Section 4.

    observer="paper": eq. (23), xhat = Q_x integral(xhat_dot) + P_x x, the integral "multiplied
    by Q_x to deal with curved surfaces as well" (Section 3); observer="ref10": the observer of
    ref. [10], xhat = integral(xhat_dot) + P_x x, which works strictly on planes.
    orientation="first_order": x_a by eq. (44), closed loop (45); "second_order": the
    quaternion loop of eq. (46) drives the orientation part of x_a instead.
    velocity="observer" (eqs. 23-24) or "difference" (no observer: the backward difference of
    the sampled q); hemisphere="positive" (eta >= 0) or "free" (sim.control.observer).
    """

    name: ClassVar[str] = "paper"

    def __init__(
        self,
        kinematics: Any,
        surface_model: Surface,
        gains: Gains,
        T: float,
        volt_per_torque: Vector,
        observer: str = "paper",
        orientation: str = "first_order",
        velocity: str = "observer",
        hemisphere: str = "positive",
    ) -> None:
        if velocity not in VELOCITIES:
            raise ValueError(f"velocity must be one of {', '.join(VELOCITIES)}: {velocity!r}")
        if hemisphere not in HEMISPHERES:
            raise ValueError(f"hemisphere must be one of {', '.join(HEMISPHERES)}: {hemisphere!r}")
        self.velocity = velocity
        self.hemisphere = hemisphere
        if observer not in OBSERVERS:
            raise ValueError(f"observer must be 'paper' or 'ref10', got {observer!r}")
        if orientation not in ORIENTATIONS:
            raise ValueError(f"orientation must be first_order or second_order: {orientation!r}")
        self.kinematics = kinematics
        self._chain = Chain(_robot_of(kinematics)).kinematics()  # geometry only
        self.gains = gains
        self.volt_per_torque = np.asarray(volt_per_torque, dtype=float)  # D_K^-1 D_n
        self.observer = observer
        self.orientation = orientation
        super().__init__(surface_model, T)

    def _kernel(self, t: float, q: Vector, lam: float, D: Vector) -> bool:
        return bool(
            observer_step(
                self.gains.params(),
                self.observer == "paper",
                self.orientation == "second_order",
                self.velocity == "difference",
                self.hemisphere == "positive",
                self._chain,
                self.surface_model.params(),
                self.volt_per_torque,
                self.T,
                t,
                q,
                lam,
                D,
                0,
                self._state,
                self._out,
                self._work,
            )  # fmt: skip
        )


class ModelBasedController(Controller):
    """Baseline: hybrid force/position control by computed torque (sim.control.baselines).

    robot: the A465 it believes (its H, C, D, g and motors); `believed`, when given, is the
    chain it computes with instead (a model error: sim.engine.loop.believed_chain)."""

    name: ClassVar[str] = "model_based"

    def __init__(
        self,
        robot: A465,
        surface_model: Surface,
        T: float,
        kx: float = ModelBased.kx,
        kv: float = ModelBased.kv,
        k_f: float = ModelBased.k_f,
        k_i: float = ModelBased.k_i,
        k_xi: float = ModelBased.k_xi,
        believed: Chain | None = None,
    ) -> None:
        self.robot = robot
        chain = believed if believed is not None else Chain(robot)
        self._chain = chain.params()
        self._viscous = chain.viscous
        self._vpt = chain.volt_per_torque
        self.params = ModelBasedParams(float(kx), float(kv), float(k_f), float(k_i), float(k_xi))
        self.gains = Gains()
        super().__init__(surface_model, T)

    def reset(self, sigma0: Vector | tuple[float, ...] | None = None) -> None:
        """sigma0 is ignored: this baseline has no sigma."""
        super().reset()

    def _kernel(self, t: float, q: Vector, lam: float, D: Vector) -> bool:
        return bool(
            model_based_step(
                self.params,
                self._chain,
                self._viscous,
                self.surface_model.params(),
                self._vpt,
                self.T,
                q,
                lam,
                D,
                0,
                self._state,
                self._out,
                self._work,
            )  # fmt: skip
        )
