"""The experiment presets of the paper: exp1..exp5 (Section 4) and sec5 (Section 5).

Every number of a preset stands here, with the section it comes from. Where the paper gives no
number, the value is this lab's choice and is marked "lab's choice". A preset is a named
sim.spec.RunSettings, frozen; a run with changed settings uses `with_overrides` (sim.spec.apply),
which validates every name and value against the one table of settings, sim.spec.SETTINGS.
"""

from __future__ import annotations

import math
from typing import Any

from sim.control.gains import Gains
from sim.model.friction import PaperFriction, polished_rolling, unpolished_finger
from sim.model.surfaces import concave_slope, paper_sphere, slope_45
from sim.model.trajectory import ForceProfile, PlaneCircleTask, SpherePathTask
from sim.spec import (
    GAIN_NAMES,
    Q_GUESS_PLANE,
    Q_GUESS_SPHERE,
    SETTING_NAMES,
    PresetError,
    RunSettings,
    SettingError,
    apply,
)

#: A preset is a named instance of the run model (sim.spec.RunSettings).
Preset = RunSettings

#: Where B sits on the circle of Experiments 1, 2, 3 and 5 [rad] (PlaneCircleTask.phase).
CIRCLE_PHASE = -2.0 * math.pi / 3.0


# --- the presets -----------------------------------------------------------------------------
def _plane_task(time_scale: float = 1.0) -> PlaneCircleTask:
    # Section 4.1: A to B in 4 s, then a circle back to B, 10 s in all (x3 for Experiment 3).
    # The circle's horizontal extremes come 2 s and 5 s after B (t = 6 s and 9 s, Section 4.1):
    # B sits 120 degrees before the first one (PlaneCircleTask.phase).
    # Lab's choice: circle radius 6 cm, A 10 cm below B, lambda_d = 20 N constant.
    return PlaneCircleTask(
        slope_45(),
        force_profile=ForceProfile(20.0),
        time_scale=time_scale,
        phase=CIRCLE_PHASE,
    )


def _exp4_task() -> SpherePathTask:
    # Section 4.3, Fig. 10: 12 s on the sphere of eq. (47). Lab's choice: a gentle S-path,
    # elevation from 24 deg up to 36 deg and back, azimuth -15 .. +15 deg, lambda_d = 20 N.
    return SpherePathTask(
        paper_sphere(),
        length=12.0,
        theta0=math.radians(24.0),
        theta_amp=math.radians(12.0),
        psi0=math.radians(-15.0),
        psi1=math.radians(15.0),
        force_profile=ForceProfile(20.0),
    )


def _sec5_task() -> SpherePathTask:
    # Section 5, Fig. 18: larger and faster (8 s), lambda_d from 200 N to about 10 N.
    # Lab's choice: elevation from 16 deg up to 40 deg and back, azimuth -35 .. +35 deg (the
    # A465 reaches it with the Jacobian's condition number below 20);
    # lambda_d = 105 + 95 cos(pi t / 8) N (200 N at t = 0, 10 N at t = 8 s).
    return SpherePathTask(
        paper_sphere(),
        length=8.0,
        theta0=math.radians(16.0),
        theta_amp=math.radians(24.0),
        psi0=math.radians(-35.0),
        psi1=math.radians(35.0),
        force_profile=ForceProfile(105.0, 95.0, 8.0),
    )


def _build() -> dict[str, Preset]:
    # Section 4: T = 10 ms, the gains of Section 4.1 as printed, and the lab's set that works on
    # this plant at T = 10 ms (Gains.section4_lab, selected by gains=lab).
    section4: dict[str, Any] = {
        "T": 0.01,
        "gains": Gains.section4(),
        "lab_gains": Gains.section4_lab(),
        "plant": "plausible",  # docs/plant_parameters.md: the printed gains hold on it
        "start": "rest",  # in contact, at rest, lambda = lambda_d (sim.engine.initial)
        # The experiments pressed a tool on a real plate: a one-sided contact (lambda >= 0, the
        # tool may lift off). Section 5's simulation is the paper's model, the bilateral
        # constraint of eq. (52). With their own settings the two give the same runs (lambda
        # stays above 15 N); a student's change can make the tool lift off only here.
        "contact": "unilateral",
    }
    plane = slope_45()
    sphere = paper_sphere()
    concave = concave_slope()
    presets = [
        Preset(
            name="exp1",
            title="Experiment 1: 45-degree plane, unpolished surface and finger (more friction)",
            section="Section 4.1, Figs. 2-6",
            **section4,
            task=_plane_task(),
            surface=plane,
            surface_model=plane,
            friction=unpolished_finger(),
            tool="tool_finger",
        ),
        Preset(
            name="exp2",
            title="Experiment 2: 45-degree plane, polished surface, rolling ball (less friction)",
            section="Section 4.1, Figs. 2-6",
            **section4,
            task=_plane_task(),
            surface=plane,
            surface_model=plane,
            friction=polished_rolling(),
            tool="tool_ball",
        ),
        Preset(
            name="exp3",
            title="Experiment 3: Experiment 1 three times slower (30 s)",
            section="Section 4.2, Figs. 7-9",
            **section4,
            task=_plane_task(time_scale=3.0),
            surface=plane,
            surface_model=plane,
            friction=unpolished_finger(),
            tool="tool_finger",
        ),
        Preset(
            name="exp4",
            title="Experiment 4: a path on the sphere of eq. (47)",
            section="Section 4.3, Figs. 10-13",
            **section4,
            task=_exp4_task(),
            surface=sphere,
            surface_model=sphere,
            friction=polished_rolling(),  # lab's choice: the paper does not say
            tool="tool_ball",
            q_guess=Q_GUESS_SPHERE,
        ),
        Preset(
            name="exp5",
            title="Experiment 5: Experiment 2 on a slightly concave plate modelled as flat",
            section="Section 4.4, Figs. 14-17",
            **section4,
            task=_plane_task(),
            surface=concave,  # the plant: a 10 mm deep dish (lab's choice, EXP5_SAG)
            surface_model=concave.flat_model,  # the controller believes it is flat
            friction=polished_rolling(),
            tool="tool_ball",
        ),
        Preset(
            name="sec5",
            title="Section 5: simulation on the sphere at T = 0.1 ms, gains of Section 5",
            section="Section 5, Figs. 18-25",
            T=1e-4,
            gains=Gains.section5(),
            task=_sec5_task(),
            surface=sphere,
            surface_model=sphere,
            friction=PaperFriction(),  # Appendix B, eqs. (50)-(51), Table IV
            max_step=1e-4,
            # one evaluation per step instead of RK4's four: within the paper's resolution
            # (tests/test_plant.py, test_sec5s_integrator_is_within_the_papers_resolution)
            integrator="ab2",
            tool="tool_ball",
            q_guess=Q_GUESS_SPHERE,
            settle_time=1.0,
        ),
    ]
    return {p.name: p for p in presets}


PRESETS: dict[str, Preset] = _build()


def get_preset(name: str) -> Preset:
    try:
        return PRESETS[name]
    except KeyError:
        raise PresetError(f"unknown preset {name!r}; choose one of {', '.join(PRESETS)}") from None


# --- overrides (the CLI's and the API's --set NAME=VALUE): sim.spec.SETTINGS ---------------
#: The flat setting names (sim.spec.SETTINGS), in the order a change applies them.
OVERRIDE_NAMES = SETTING_NAMES


def with_overrides(preset: Preset, overrides: dict[str, Any]) -> Preset:
    """A copy of the settings with flat settings changed by name (sim.spec.apply, validated).

    Gains take the paper's names (Kp, lambda_x, lambda_z, k_gamma, k_beta, xi1, xi2, kd, k1,
    k_eps); a scalar sets all entries of a diagonal gain. A switch of the surface between the
    plate and the sphere takes its path from the preset that has one (sim.spec.PATH_DONOR).
    """
    return apply(preset, overrides, PRESETS)


__all__ = [
    "GAIN_NAMES",
    "OVERRIDE_NAMES",
    "PRESETS",
    "Q_GUESS_PLANE",
    "Q_GUESS_SPHERE",
    "Preset",
    "PresetError",
    "SettingError",
    "get_preset",
    "with_overrides",
]
