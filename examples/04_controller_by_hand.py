"""04 - The controller of eqs. (12)-(45) stepped by hand, one sample at a time, on the plant.

What it shows: the closed loop of Section 3 written out as a student would write it, with the
Python-facing classes: the plant (sim.engine.plant.Plant: the A465 of Appendix B on the
surface, eq. (52) for lambda with Baumgarte's eq. (54)) and the control-observer
(sim.control.controller.ForceControlObserver). Each sample k, t = k T:

    q(kT), lambda(kT)   = plant.measure(T)        what the controller may read (Section 4)
    out                 = controller.step(...)    eqs. (12)-(45): x, Delta x (12), z (13),
                                                  s (16), Delta F (17), x_hat (23)-(24),
                                                  sigma (31), s_o (39), V (40), x_a (44)
    plant.step(V, T)                              V held for T (zero-order hold), RK4

It starts Experiment 1 the way the lab does (sim.engine.initial: at rest, in contact, pressing
with lambda_d; sigma(0) of eq. (31) set so that the first V holds it), prints the sliding
variable s, sigma, the observer error z and the voltages V of the first samples, and checks
the hand-made loop against the one engine (sim.engine.loop.Engine), which runs the same
kernels compiled together: they agree to rounding.

Run it:   .venv/bin/python examples/04_controller_by_hand.py              (the first 8 samples)
          .venv/bin/python examples/04_controller_by_hand.py --samples 3
"""

from __future__ import annotations

import argparse

import numpy as np

from sim import A465, Engine, Recorder, get_preset
from sim.control.controller import ForceControlObserver
from sim.engine.initial import initial_state
from sim.engine.plant import Plant, PlantConfig
from sim.engine.runner import initial_configuration, plant_robot_for


def vec(v: np.ndarray, scale: float = 1.0) -> str:
    return "[" + " ".join(f"{x * scale:+.3e}" for x in v) + "]"


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=8, help="how many samples to step")
    parser.add_argument("--preset", default="exp1")
    args = parser.parse_args(argv)
    s = get_preset(args.preset)
    T = s.T

    # The controller knows the kinematics and the motors' constants (D_K^-1 D_n of eq. 40),
    # never the masses, C, g or the friction; the plant simulates the preset's parameter set.
    robot = A465()
    plant_robot = plant_robot_for(s, robot)
    controller = ForceControlObserver(
        robot, s.surface_model, s.gains, T, robot.motors.volt_per_torque
    )
    q0 = initial_configuration(s, robot)  # the tool on the path's start, zero initial error
    start = initial_state(s, plant_robot, controller, q0)  # V_hold and sigma(0)
    controller.reset(start.sigma_array)
    config = PlantConfig(
        surface=s.surface, friction=s.friction, joint_friction=s.joint_friction,
        perturbation=s.perturbation, alpha=s.alpha, beta=s.beta, contact=s.contact,
        max_step=s.max_step, sensors=s.sensors,
    )  # fmt: skip
    plant = Plant(plant_robot, config, q0, V0=start.V_array)

    print(f"{s.name}: T = {T * 1e3:g} ms, start = {s.start}, lambda_d(0) = {s.task(0.0).lam:g} N")
    V_hand = []
    for k in range(args.samples):
        t = k * T
        q, lam = plant.measure(T)  # Section 4: q sampled at T and the measured contact force
        out = controller.step(t, q, lam, s.task(t))  # eqs. (12)-(45), one sample
        print(f"k = {k}  t = {t:.3f} s  lambda = {lam:.4f} N  Delta lambda (eq. 15) = "
              f"{lam - out.lam_d:+.4e} N  Delta F (eq. 17) = {out.delta_F:+.4e} N s")  # fmt: skip
        print(f"  s     (eq. 16) = {vec(out.s)}")
        print(f"  sigma (eq. 31) = {vec(out.sigma)}")
        print(f"  z     (eq. 13) = {vec(out.z[:3], 1e3)} mm  (observer error x - x_hat)")
        print(f"  V     (eq. 40) = {vec(out.V)} V")
        V_hand.append(out.V)
        plant.step(out.V, T)  # the plant holds V for T (Appendix B's dynamics, eq. 52)

    # the same samples by the one engine: the same kernels, compiled together
    engine = Engine(s, "paper")
    rec = Recorder(args.samples)
    engine.advance(args.samples, rec)
    diff = np.abs(np.array(V_hand) - rec.trimmed()["V"]).max()
    print(f"largest |V by hand - V of the engine| over {args.samples} samples: {diff:.3e} V")


if __name__ == "__main__":
    main()
