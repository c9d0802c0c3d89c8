"""How a run starts: the plant's input and the controller's integral state at t = 0.

A real experiment of Section 4 starts with the arm brought into contact by the operator and
held there: at rest, pressing with the desired force. The lab's run starts the same way when the
preset says start = "rest" (every Section 4 preset):

* The plant holds, from before the first sample, the input that keeps the arm at rest at q(0)
  pressing with lambda_d(0). At rest (qd = 0, so C qd = 0 and every friction term is zero) the
  plant equation of Appendix B reduces to

      D_n^-1 D_K V_hold = g(q0) + J^T(q0) J_phix^T(p0) lambda_d(0)          [V]

  with the plant's own model (its g, its motors, the true surface): the model is used here only
  to set up the initial condition, as the operator's jog brings the real arm into contact.
* The controller's integral sigma(0) (eq. 31) is set so that its first output, eq. (40), is that
  same V_hold. At t = 0 every tracking and observer error is zero, s = 0 and s_o = K_gamma sigma
  (eqs. 29, 39), so the first output is affine in sigma(0):

      V(0) = V_nom - Kp J^-1 (K_gamma sigma(0))
      =>  sigma(0) = -K_gamma^-1 J Kp^-1 (V_hold - V_nom)

  where V_nom is the first output with sigma(0) = 0, computed by the controller itself. sigma is
  the integral that carries the gravity load in steady state (the controller knows no g(q));
  starting it at its holding value is what the controller would have integrated after a hold.

start = "zero" is the old start: V = 0 held and every integral zero, so the arm drops onto the
surface at t = 0 (exp1: lambda(0) = 156 N on the plausible plant, 133 N on the printed one,
against lambda_d = 20 N).

Only this module and the plant read the model for the start; the controller only receives
sigma(0) through its reset. The one engine (sim.engine.loop.Engine) holds V_hold from before the
first sample and starts its compiled controller's state with sigma(0). `preset` is any settings
object with task, surface and start (sim.spec.RunSettings; start "zero" if absent).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sim.control.controller import Controller, ForceControlObserver
from sim.model.robot import A465

Vector = NDArray[np.float64]

START_NAMES = ("rest", "zero")


@dataclass(frozen=True)
class InitialState:
    """V held by the plant before the first sample [V] and sigma(0) of eq. (31) (None: zero)."""

    V: tuple[float, ...]
    sigma: tuple[float, ...] | None = None

    @property
    def V_array(self) -> Vector:
        return np.asarray(self.V, dtype=float)

    @property
    def sigma_array(self) -> Vector:
        return np.zeros(6) if self.sigma is None else np.asarray(self.sigma, dtype=float)


ZERO_START = InitialState(V=(0.0,) * 6)


def holding_voltage(preset: Any, plant_robot: A465, q0: Vector) -> Vector:
    """V_hold = (D_n^-1 D_K)^-1 (g(q0) + J^T J_phix^T lambda_d(0)): the arm at rest at q0 pressing
    on the true surface with lambda_d(0) [V] (module docstring)."""
    q0 = np.asarray(q0, dtype=float)
    p0 = plant_robot.fk(q0)[:3, 3]
    Jv = plant_robot.jacobian(q0)[:3]
    lam_d, _ = preset.task.force(0.0)
    torque = plant_robot.gravity(q0) + Jv.T @ (preset.surface.gradient(p0) * lam_d)
    return np.asarray(torque / plant_robot.motors.torque_per_volt, dtype=float)


def initial_state(
    preset: Any, plant_robot: A465, controller: Controller | None, q0: Vector
) -> InitialState:
    """The start of a run for preset.start: ZERO_START, or the holding start of the docstring.

    `controller` must be freshly reset; it is stepped once at t = 0 to read V_nom and left reset.
    None: a controller of one's own (sim.control.user), which is given V_hold at its reset and
    sets its own integrals from it.
    """
    if getattr(preset, "start", "zero") == "zero":
        return ZERO_START
    V_hold = holding_voltage(preset, plant_robot, q0)
    if not isinstance(controller, ForceControlObserver):  # no sigma (the model-based baseline)
        return InitialState(V=tuple(float(v) for v in V_hold))
    q0 = np.asarray(q0, dtype=float)
    lam_d, _ = preset.task.force(0.0)
    V_nom = controller.step(0.0, q0, lam_d, preset.task(0.0)).V
    controller.reset()
    g = controller.gains
    J = controller.kinematics.jacobian(q0)
    # where K_gamma = 0 (Remark 5.1: integral gains kept zero) sigma cannot carry the holding
    # input: its sigma(0) stays 0 and the first output there is V_nom's (the arm sags at t = 0)
    k_gamma = g.vec("k_gamma")
    held = -(J @ ((V_hold - V_nom) / np.asarray(g.Kp, dtype=float)))
    sigma0 = np.divide(held, k_gamma, out=np.zeros(6), where=k_gamma != 0.0)
    return InitialState(V=tuple(float(v) for v in V_hold), sigma=tuple(float(s) for s in sigma0))
