"""Friction a student can inject: at the contact (eqs. 50-51 and stronger models), at the joints,
and an external perturbation tau_p (Remark 2.1).

Contact friction enters the plant of Appendix B as -J^T [f_f; 0]: f_f [N] is the resisting force
the surface applies to the tool, with the sign of the tool's velocity (the surface pushes back
with -f_f). Every contact model here is affine in the normal force,

    f_f = a(v, w) + |lambda| b(v, w),

with v the tool's linear velocity (3-vector, base frame), n the unit surface normal and w the
model's internal state (LuGre's bristle deflection). The plant uses that form to solve for lambda
and f_f together (no lag of one step in the normal force).

Each model owns its kernel and its parameter packing: `params()` gives a `FrictionParams`
(the model's kind and its own named tuple of parameters), `contact_friction` below runs the
kernel of that kind. The Python methods coefficients() and state_derivative() call the same
kernels as the compiled loop. To add a model: a class with its named tuple, a field of
FrictionParams and one branch of contact_friction, all in this file (plus its test).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from numba import njit
from numpy.typing import NDArray

from sim.model.kernel import ALLOCATING, KERNEL

Vector = NDArray[np.float64]

#: Steel on aluminium, dry (the materials of Appendix B): kinetic and static coefficients.
#: Appendix B's Table IV uses these same numbers, 0.47 and 0.61, as if they were a force [N] and
#: a viscous coefficient [N s/m]; this lab offers them as coefficients of friction too.
MU_STEEL_ALUMINIUM_KINETIC = 0.47
MU_STEEL_ALUMINIUM_STATIC = 0.61


#: Model kinds of FrictionParams.kind (one kernel branch each).
F_NONE, F_PAPER, F_COULOMB, F_LUGRE, F_STRIBECK = 0, 1, 2, 3, 4


class PaperParams(NamedTuple):
    b: NDArray[np.float64]  # B_v per base axis, eq. (50) [N s/m]
    cb: NDArray[np.float64]  # B_C per base axis, eq. (51) [N]


class CoulombParams(NamedTuple):
    mu: float
    viscous: float  # [N s/m]
    v_smooth: float  # [m/s]


class LuGreParams(NamedTuple):
    mu_c: float
    mu_s: float
    v_s: float  # [m/s]
    sigma0: float  # [1/m]
    sigma1: float  # [s/m]
    sigma2: float  # [N s/m]
    v_d: float  # [m/s]


class StribeckParams(NamedTuple):
    mu_c: float
    mu_s: float
    v_s: float  # [m/s]
    v_smooth: float  # [m/s]
    viscous: float  # [N s/m]


class FrictionParams(NamedTuple):
    """A contact friction model as the kernel reads it: its kind and its parameters by name
    (the parts of the other kinds hold their defaults and are not read)."""

    kind: int
    paper: PaperParams
    coulomb: CoulombParams
    lugre: LuGreParams
    stribeck: StribeckParams


def _params(kind: int, **part: NamedTuple) -> FrictionParams:
    base = {
        "paper": PaperParams(np.zeros(3), np.zeros(3)),
        "coulomb": CoulombParams(0.0, 0.0, 0.0),
        "lugre": LuGreParams(0.0, 1.0, 1.0, 0.0, 0.0, 0.0, 1.0),
        "stribeck": StribeckParams(0.0, 0.0, 1.0, 0.0, 0.0),
    }
    base.update(part)
    return FrictionParams(kind, **base)  # type: ignore[arg-type]


@njit(**KERNEL)
def contact_friction(fp, v, n, w, a, b, dw):
    """(a, b) of f_f = a + |lambda| b and the state derivative dw/dt, all 3-vectors.

    v: tool velocity [m/s], n: unit surface normal, w: the model's state (LuGre's bristle
    deflection [m]; zeros for static models).
    """
    for k in range(3):
        a[k] = 0.0
        b[k] = 0.0
        dw[k] = 0.0
    if fp.kind == F_PAPER:  # B_v v + B_C sign(v), eqs. (50)-(51)
        for k in range(3):
            a[k] = fp.paper.b[k] * v[k] + fp.paper.cb[k] * np.sign(v[k])
        return
    if fp.kind == F_NONE:
        return
    vn = v[0] * n[0] + v[1] * n[1] + v[2] * n[2]
    vt0, vt1, vt2 = v[0] - vn * n[0], v[1] - vn * n[1], v[2] - vn * n[2]
    speed = math.sqrt(vt0 * vt0 + vt1 * vt1 + vt2 * vt2)
    if fp.kind == F_COULOMB:  # mu |lambda| v_t / |v_t| (tanh-smoothed) + viscous v_t
        c = fp.coulomb
        if speed != 0.0:
            d0, d1, d2 = vt0 / speed, vt1 / speed, vt2 / speed
            if c.v_smooth > 0.0:
                th = math.tanh(speed / c.v_smooth)
                d0, d1, d2 = d0 * th, d1 * th, d2 * th
            a[0], a[1], a[2] = c.viscous * vt0, c.viscous * vt1, c.viscous * vt2
            b[0], b[1], b[2] = c.mu * d0, c.mu * d1, c.mu * d2
        return
    if fp.kind == F_STRIBECK:  # |lambda| g(|v_t|) tanh(|v_t| / v_smooth) v_t / |v_t| + viscous v_t
        st = fp.stribeck
        if speed != 0.0:
            x = speed / st.v_s
            g = st.mu_c + (st.mu_s - st.mu_c) * math.exp(-(x * x))
            th = math.tanh(speed / st.v_smooth) if st.v_smooth > 0.0 else 1.0
            c = g * th / speed
            a[0], a[1], a[2] = st.viscous * vt0, st.viscous * vt1, st.viscous * vt2
            b[0], b[1], b[2] = c * vt0, c * vt1, c * vt2
        return
    if fp.kind == F_LUGRE:  # dw = v_t - sigma0 |v_t| w_t / g, f_f = |lambda| (...) + sigma2 v_t
        g = fp.lugre
        wn = w[0] * n[0] + w[1] * n[1] + w[2] * n[2]
        wt0, wt1, wt2 = w[0] - wn * n[0], w[1] - wn * n[1], w[2] - wn * n[2]
        x = speed / g.v_s
        gs = g.mu_c + (g.mu_s - g.mu_c) * math.exp(-(x * x))
        k0 = g.sigma0 * speed
        dw[0] = vt0 - k0 * wt0 / gs
        dw[1] = vt1 - k0 * wt1 / gs
        dw[2] = vt2 - k0 * wt2 / gs
        x = speed / g.v_d
        s1 = g.sigma1 * math.exp(-(x * x))  # bristle damping fading with speed
        dn = dw[0] * n[0] + dw[1] * n[1] + dw[2] * n[2]
        a[0], a[1], a[2] = g.sigma2 * vt0, g.sigma2 * vt1, g.sigma2 * vt2
        b[0] = g.sigma0 * wt0 + s1 * (dw[0] - dn * n[0])
        b[1] = g.sigma0 * wt1 + s1 * (dw[1] - dn * n[1])
        b[2] = g.sigma0 * wt2 + s1 * (dw[2] - dn * n[2])


@njit(**ALLOCATING)
def _contact_friction(fp, v, n, w):
    a, b, dw = np.empty(3), np.empty(3), np.empty(3)
    contact_friction(fp, v, n, w, a, b, dw)
    return a, b, dw


def _v3(x: Vector) -> Vector:
    return np.ascontiguousarray(x, dtype=float)


class ContactFriction(ABC):
    """A contact friction law f_f = a + |lambda| b, with optional internal state."""

    name: str
    state_size: int = 0

    @abstractmethod
    def params(self) -> FrictionParams:
        """This model as its kernel reads it."""

    def _kernel(self, v: Vector, n: Vector, w: Vector) -> tuple[Vector, Vector, Vector]:
        w3 = np.zeros(3)
        w3[: np.size(w)] = np.asarray(w, dtype=float).ravel()[:3]
        return _contact_friction(self.params(), _v3(v), _v3(n), w3)

    def coefficients(self, v: Vector, n: Vector, w: Vector) -> tuple[Vector, Vector]:
        """(a, b) of f_f = a + |lambda| b, both 3-vectors [N] and [-]."""
        a, b, _ = self._kernel(v, n, w)
        return a, b

    def state_derivative(self, v: Vector, n: Vector, w: Vector) -> Vector:
        """dw/dt of the internal state (empty for static models)."""
        return self._kernel(v, n, w)[2][: self.state_size]

    def initial_state(self) -> Vector:
        return np.zeros(self.state_size)


@dataclass(frozen=True)
class NoFriction(ContactFriction):
    """A frictionless contact."""

    name: str = "none"

    def params(self) -> FrictionParams:
        return _params(F_NONE)


@dataclass(frozen=True)
class PaperFriction(ContactFriction):
    """The paper's contact friction, Appendix B: f_f = B_v xdot + B_C sign(xdot), eqs. (50)-(51).

    Per base axis, independent of the normal force, with Table IV's b = 0.61 N s/m and
    cb = 0.47 N. `sign` is the true sign function, as printed.
    """

    b: tuple[float, float, float] = (0.61, 0.61, 0.61)  # B_v, eq. (50) [N s/m]
    cb: tuple[float, float, float] = (0.47, 0.47, 0.47)  # B_C, eq. (51) [N]
    name: str = "paper"

    def params(self) -> FrictionParams:
        b = np.asarray(self.b, dtype=float)
        cb = np.asarray(self.cb, dtype=float)
        return _params(F_PAPER, paper=PaperParams(b, cb))


@dataclass(frozen=True)
class CoulombFriction(ContactFriction):
    """Coulomb friction proportional to the normal force: |f_f| = mu |lambda|, opposing sliding.

    f_f = mu |lambda| v_t / |v_t| (+ viscous v_t), with v_t the tangential velocity. With
    `v_smooth` > 0 the direction is regularised, mu |lambda| tanh(|v_t| / v_smooth) v_t / |v_t|:
    no force at rest (no stiction) but no chattering either. `v_smooth` = 0 is the discontinuous
    law, which chatters when sampled.
    """

    mu: float = MU_STEEL_ALUMINIUM_KINETIC
    viscous: float = 0.0  # [N s/m]
    v_smooth: float = 0.0  # [m/s]; 0 = exact sign
    name: str = "coulomb"

    def params(self) -> FrictionParams:
        c = CoulombParams(float(self.mu), float(self.viscous), float(self.v_smooth))
        return _params(F_COULOMB, coulomb=c)


@dataclass(frozen=True)
class LuGreFriction(ContactFriction):
    """The LuGre model of the paper's ref. [8] (Canudas de Wit et al. 1995), normal-force scaled.

            dw/dt = v_t - sigma0 |v_t| w / g(v_t),   g = mu_c + (mu_s - mu_c) exp(-(|v_t|/v_s)^2)
            f_f   = |lambda| (sigma0 w + sigma1(v_t) dw/dt) + sigma2 v_t
            sigma1(v) = sigma1 exp(-(|v| / v_d)^2)

    The bristle damping fades with speed (Canudas de Wit et al. 1995, Section 3): with a constant
    sigma1 the friction coefficient sigma1 dw/dt ~ sigma1 v would exceed mu_s when sliding starts
    and make the contact problem inconsistent (Painleve's paradox).

        w [m] is the mean bristle deflection (tangential); the friction coefficient sigma0 w + ...
        is dimensionless. It has stiction (break-away at mu_s |lambda|), the Stribeck effect and
        pre-sliding displacement of about mu_s / sigma0.
    """

    mu_c: float = MU_STEEL_ALUMINIUM_KINETIC
    mu_s: float = MU_STEEL_ALUMINIUM_STATIC
    v_s: float = 0.01  # Stribeck velocity [m/s]
    sigma0: float = 2000.0  # bristle stiffness per newton of normal force [1/m]
    sigma1: float = 20.0  # bristle damping per newton of normal force [s/m]
    sigma2: float = 0.0  # viscous [N s/m]
    v_d: float = 0.001  # speed at which the bristle damping fades [m/s]
    name: str = "lugre"
    state_size: int = field(default=3, init=False)

    def params(self) -> FrictionParams:
        g = LuGreParams(
            float(self.mu_c), float(self.mu_s), float(self.v_s), float(self.sigma0),
            float(self.sigma1), float(self.sigma2), float(self.v_d),
        )  # fmt: skip
        return _params(F_LUGRE, lugre=g)


@dataclass(frozen=True)
class StribeckFriction(ContactFriction):
    """Coulomb friction with the Stribeck effect, static (no bristle state): LuGre's steady state.

        f_f = |lambda| g(|v_t|) tanh(|v_t| / v_smooth) v_t / |v_t| + viscous v_t,
        g(v) = mu_c + (mu_s - mu_c) exp(-(v / v_s)^2)

    The coefficient falls from mu_s when sliding starts to mu_c at speeds well above v_s: the
    negative slope that makes stick-slip. `v_smooth` > 0 regularises the direction at rest
    (no stiction is held: a static model has no pre-sliding displacement, LuGre has).
    """

    mu_c: float = MU_STEEL_ALUMINIUM_KINETIC
    mu_s: float = MU_STEEL_ALUMINIUM_STATIC
    v_s: float = 0.01  # Stribeck velocity [m/s]
    v_smooth: float = 1e-3  # [m/s]
    viscous: float = 0.0  # [N s/m]
    name: str = "stribeck"

    def params(self) -> FrictionParams:
        st = StribeckParams(
            float(self.mu_c), float(self.mu_s), float(self.v_s), float(self.v_smooth),
            float(self.viscous),
        )  # fmt: skip
        return _params(F_STRIBECK, stribeck=st)


@dataclass(frozen=True)
class JointFriction:
    """Extra friction at the joints: viscous [N m s/rad] and Coulomb [N m] per joint.

    tau_f = viscous qdot + coulomb sign(qdot) (tanh(qdot / v_smooth) when v_smooth > 0). It adds
    to the D + D_n^-1 D_f of Appendix B; the controller is never told.
    """

    viscous: tuple[float, ...] = (0.0,) * 6
    coulomb: tuple[float, ...] = (0.0,) * 6
    v_smooth: float = 0.0  # [rad/s]

    def params(self) -> JointFrictionParams:
        return JointFrictionParams(
            not self.is_zero,
            np.asarray(self.viscous, dtype=float).copy(),
            np.asarray(self.coulomb, dtype=float).copy(),
            float(self.v_smooth),
        )

    def torque(self, dq: Vector) -> Vector:
        out = np.zeros(len(self.viscous))
        joint_friction(self.params(), np.ascontiguousarray(dq, dtype=float), out)
        return out

    @property
    def is_zero(self) -> bool:
        return not (any(self.viscous) or any(self.coulomb))


class JointFrictionParams(NamedTuple):
    active: bool
    viscous: NDArray[np.float64]  # [N m s/rad]
    coulomb: NDArray[np.float64]  # [N m]
    v_smooth: float  # [rad/s]


@njit(**KERNEL)
def joint_friction(jp, dq, out):
    """out = tau_f(qd) = viscous qd + coulomb sign(qd) (or tanh(qd / v_smooth)) [N m]."""
    for i in range(dq.shape[0]):
        if not jp.active:
            out[i] = 0.0
            continue
        sg = math.tanh(dq[i] / jp.v_smooth) if jp.v_smooth > 0.0 else np.sign(dq[i])
        out[i] = jp.viscous[i] * dq[i] + jp.coulomb[i] * sg


@dataclass(frozen=True)
class Perturbation:
    """External perturbation tau_p(t) = amplitude sin(2 pi frequency t + phase), eq. (1).

    Bounded with a bounded derivative, as Section 2 requires. amplitude [N m] per joint.
    """

    amplitude: tuple[float, ...] = (0.0,) * 6
    frequency: float = 1.0  # [Hz]
    phase: tuple[float, ...] = (0.0,) * 6

    def params(self) -> PerturbationParams:
        return PerturbationParams(
            not self.is_zero,
            np.asarray(self.amplitude, dtype=float).copy(),
            float(self.frequency),
            np.asarray(self.phase, dtype=float).copy(),
        )

    def torque(self, t: float) -> Vector:
        out = np.zeros(len(self.amplitude))
        perturbation(self.params(), float(t), out)
        return out

    @property
    def is_zero(self) -> bool:
        return not any(self.amplitude)


class PerturbationParams(NamedTuple):
    active: bool
    amplitude: NDArray[np.float64]  # [N m]
    frequency: float  # [Hz]
    phase: NDArray[np.float64]  # [rad]


@njit(**KERNEL)
def perturbation(pp, t, out):
    """out = tau_p(t) = amplitude sin(2 pi frequency t + phase) [N m] (eq. 1); 0 if inactive."""
    for i in range(out.shape[0]):
        if pp.active:
            out[i] = pp.amplitude[i] * math.sin(2.0 * np.pi * pp.frequency * t + pp.phase[i])
        else:
            out[i] = 0.0


# --- presets for the two set-ups of Fig. 3 ----------------------------------------------------
def polished_rolling() -> ContactFriction:
    """Fig. 3a: polished surface, rolling-ball end-effector (less friction): rolling, mu = 0.02."""
    return CoulombFriction(mu=0.02, viscous=0.61, v_smooth=1e-3, name="polished_rolling")


def unpolished_finger() -> ContactFriction:
    """Fig. 3b: unpolished surface, finger (more friction): dry steel on aluminium, LuGre."""
    return LuGreFriction(name="unpolished_finger")


CONTACT_FRICTION_PRESETS = {
    "none": NoFriction,
    "paper": PaperFriction,
    "coulomb": CoulombFriction,
    "coulomb_smooth": lambda: CoulombFriction(v_smooth=1e-3, name="coulomb_smooth"),
    "lugre": LuGreFriction,
    "stribeck": StribeckFriction,
    "polished_rolling": polished_rolling,
    "unpolished_finger": unpolished_finger,
}
