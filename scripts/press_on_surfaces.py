"""Put the A465 on each surface, push with a constant voltage, and watch lambda, friction, drift.

    .venv/bin/python scripts/press_on_surfaces.py [--friction lugre] [--seconds 1.0]

No controller: the voltage is held constant (zero-order hold at T = 10 ms). It presses with
30 N against gravity (statics, V = (J^T J_phix^T 30 N + g(q)) / (D_n^-1 D_K)) and adds a
tangential push, so the tool slides along the surface while friction resists.
"""

from __future__ import annotations

import argparse

import numpy as np

from sim.engine.plant import Plant, PlantConfig
from sim.model.friction import CONTACT_FRICTION_PRESETS
from sim.model.robot import A465
from sim.model.surfaces import Surface, concave_slope, paper_sphere, slope_45, tangent_frame

Q_GUESS = {
    "slope_45": (0.2, 1.5, -0.3, -0.3, -0.5, 0.4),
    "concave_slope": (0.2, 1.5, -0.3, -0.3, -0.5, 0.4),
    "sphere": (0.0, 1.2, 0.3, 0.0, 0.8, 0.0),
}


def start_point(surface: Surface) -> np.ndarray:
    if surface.name == "sphere":
        c, r = np.asarray(surface.center), surface.radius  # type: ignore[attr-defined]
        return c + r * np.array([-np.cos(np.radians(30)), 0.0, np.sin(np.radians(30))])
    return np.asarray(surface.point, dtype=float)  # type: ignore[attr-defined]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--friction", default="unpolished_finger", choices=CONTACT_FRICTION_PRESETS)
    parser.add_argument("--seconds", type=float, default=1.0)
    parser.add_argument(
        "--push",
        type=float,
        default=25.0,
        help="tangential push [N] (the finger sticks below mu_s lambda = 18.3 N)",
    )
    args = parser.parse_args()
    robot = A465()
    T = 0.01
    for surface in (slope_45(), paper_sphere(), concave_slope()):
        p0 = surface.project(start_point(surface))
        R = tangent_frame(surface.gradient(p0))
        q0 = robot.ik(p0, R, np.array(Q_GUESS[surface.name]))
        J = robot.jacobian(q0)
        wrench = np.r_[30.0 * surface.gradient(p0) + args.push * R[:, 1], 0.0, 0.0, 0.0]
        V = (J.T @ wrench + robot.gravity(q0)) / robot.motors.torque_per_volt
        friction = CONTACT_FRICTION_PRESETS[args.friction]()  # type: ignore[operator]
        plant = Plant(robot, PlantConfig(surface=surface, friction=friction), q0)
        max_phi = 0.0
        print(f"\n{surface.name}: pressing 30 N, pushing {args.push:g} N along t2, {friction.name}")
        print("   t [s]  lambda [N]  |f_f| [N]  speed [m/s]  phi [m]")
        for k in range(int(round(args.seconds / T))):
            s = plant.step(V, T)
            max_phi = max(max_phi, abs(s.phi))
            if k % 10 == 9:
                speed = np.linalg.norm(s.pdot)
                f = np.linalg.norm(s.f_f)
                print(f"  {s.t:6.2f}  {s.lam:10.3f}  {f:9.3f}  {speed:11.4f}  {s.phi:+.2e}")
        print(f"  max |phi| over the run: {max_phi:.2e} m")


if __name__ == "__main__":
    main()
