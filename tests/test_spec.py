"""The run model (sim.spec): validation that names the rule, diff, JSON in and out, the timeline.

The expected values are the paper's printed numbers (Section 4.1's k_d = 100, Appendix B's
steel-on-aluminium 0.47) and the rules as the paper states them (eq. 54: alpha, beta > 0), not
values read back from the code under test.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sim import spec
from sim.control.controller import GainError, Gains
from sim.experiments import PRESETS, get_preset, with_overrides
from sim.model.friction import LuGreFriction
from sim.model.surfaces import Sphere
from sim.spec import SETTINGS, PresetError, SettingError, Timeline, diff, from_json, to_json


# --- validation: the message names the setting, the rule and the paper's equation ------------
@pytest.mark.parametrize(
    ("change", "words"),
    [
        ({"T": -0.01}, ["T = -0.01", "T > 1e-09", "[s]", "Section 3"]),
        ({"alpha": 0.0}, ["alpha = 0.0", "alpha > 0", "[1/s]", "eq. (54)"]),
        ({"beta": math.inf}, ["beta = inf", "finite", "eq. (54)"]),
        ({"b": 0.5}, ["b = 0.5", "does not apply to the 'unpolished_finger'"]),
        ({"mu": -0.1}, ["mu = -0.1", "mu >= 0"]),
        ({"friction": "sand"}, ["friction = 'sand'", "one of none, paper", "eqs. (50)-(51)"]),
        ({"controller": "pid"}, ["controller = 'pid'", "ref10", "eqs. (12)-(45)"]),
        ({"sensor_seed": 1.5}, ["sensor_seed = 1.5", "a whole number"]),
        ({"force_noise": True}, ["force_noise = True", "needs a number"]),
        ({"duration": 1e-4}, ["duration", "at least one sample of T = 0.01 s"]),
        ({"velocity": "measured"}, ["velocity = 'measured'", "observer, difference", "(23)-(24)"]),
        ({"quaternion_hemisphere": "north"}, ["one of positive, free", "Remark 3.2"]),
    ],
)
def test_a_refusal_names_the_setting_the_rule_and_the_equation(
    change: dict[str, object], words: list[str]
) -> None:
    with pytest.raises(PresetError) as info:
        with_overrides(get_preset("exp1"), change)
    for word in words:
        assert word in str(info.value), str(info.value)


def test_a_gain_refusal_names_the_equation() -> None:
    with pytest.raises(GainError, match=r"k_d > 0, eq. \(24\)"):
        with_overrides(get_preset("exp1"), {"kd": -1.0})


def test_an_unknown_setting_lists_the_vocabulary() -> None:
    with pytest.raises(PresetError, match="unknown setting.*colour.*settings are: controller"):
        with_overrides(get_preset("exp1"), {"colour": 1})


def test_settings_cannot_be_built_invalid() -> None:
    """RunSettings validates on construction too (JSON from a bundle goes through here)."""
    doc = to_json(get_preset("exp1"))
    doc["alpha"] = -5.0
    with pytest.raises(SettingError, match=r"alpha = -5.0 is not allowed.*eq. \(54\)"):
        from_json(doc)
    doc = to_json(get_preset("exp1"))
    doc["friction"]["mu_c"] = -0.2  # LuGre's mu_c is the flat setting mu
    with pytest.raises(SettingError, match="mu = -0.2"):
        from_json(doc)


# --- diff and what restarts a run ------------------------------------------------------------
def test_diff_names_what_changed_with_old_and_new_values() -> None:
    exp1 = get_preset("exp1")  # Section 4.1 as printed: k_d = 100; LuGre with mu_c = 0.47
    changed = with_overrides(exp1, {"mu": 0.3, "kd": 50.0})
    assert diff(exp1, changed) == {"kd": (100.0, 50.0), "mu": (0.47, 0.3)}
    assert diff(exp1, exp1) == {}
    assert spec.restarts(exp1, changed) == []
    assert spec.restarts(exp1, with_overrides(exp1, {"T": 0.005})) == ["T"]


def test_the_velocity_and_the_hemisphere_round_trip_and_restart_the_run(
    tmp_path: Path,
) -> None:
    """velocity (eqs. 23-24's observer or a backward difference) and quaternion_hemisphere
    (Remark 3.2's quaternion with eta >= 0, or either sign) are read back by name, through
    JSON and from `forcelab run --set`, and changing either needs a new run at t = 0."""
    import numpy as np

    from app.cli import main, parse_setting
    from sim.engine.runner import run

    exp1 = get_preset("exp1")
    assert (exp1.velocity, exp1.quaternion_hemisphere) == ("observer", "positive")
    changed = with_overrides(exp1, {"velocity": "difference", "quaternion_hemisphere": "free"})
    assert SETTINGS["velocity"].get(changed) == "difference"
    assert SETTINGS["quaternion_hemisphere"].get(changed) == "free"
    assert diff(exp1, changed) == {
        "velocity": ("observer", "difference"), "quaternion_hemisphere": ("positive", "free"),
    }  # fmt: skip
    assert sorted(spec.restarts(exp1, changed)) == ["quaternion_hemisphere", "velocity"]
    assert from_json(json.loads(json.dumps(to_json(changed)))) == changed
    assert parse_setting("velocity=difference") == ("velocity", "difference")
    out = tmp_path / "run"
    args = ["run", "exp1", "--set", "velocity=difference", "--set", "duration=0.1"]
    assert main([*args, "--set", "quaternion_hemisphere=free", "--out", str(out), "--quiet"]) == 0
    rows = np.genfromtxt(out / "trace.csv", delimiter=",", names=True)
    z = np.array([rows[f"z{i}"] for i in range(1, 7)])
    assert len(rows) == 10 and np.all(z == 0.0)  # no observer: x_hat = x (eq. 13's z = 0)
    observed = run("exp1", duration=0.1).data["z"]
    assert np.abs(observed).max() > 0
    assert main(["run", "exp1", "--set", "velocity=tacho", "--out", str(tmp_path / "x")]) == 2


def test_the_gain_sets_go_back_and_forth() -> None:
    exp1 = get_preset("exp1")
    lab = with_overrides(exp1, {"gains": "lab"})
    assert lab.gains == Gains.section4_lab() and lab.gain_set == "lab"
    back = with_overrides(lab, {"gains": "paper"})
    assert back.gains == Gains.section4() and back.gain_set == "paper"
    with pytest.raises(SettingError, match="sec5 has no lab gains"):
        with_overrides(get_preset("sec5"), {"gains": "lab"})


def test_a_surface_family_switch_takes_the_path_of_a_preset_of_that_surface() -> None:
    exp1 = get_preset("exp1")
    on_sphere = with_overrides(exp1, {"surface": "sphere"})
    assert isinstance(on_sphere.surface, Sphere) and on_sphere.task == PRESETS["exp4"].task
    assert on_sphere.q_guess == PRESETS["exp4"].q_guess
    assert "surface" in spec.restarts(exp1, on_sphere)
    with pytest.raises(SettingError, match="needs a path on it"):
        spec.apply(exp1, {"surface": "sphere"})  # without the catalogue: refused, not guessed


def test_a_curved_plate_the_controller_believes_flat() -> None:
    exp5 = get_preset("exp5")
    assert spec.values(exp5)["surface_model"] == "flat"
    told = with_overrides(exp5, {"surface_model": "true"})
    assert told.surface_model == told.surface
    convex = with_overrides(exp5, {"surface": "convex plate"})  # still believed flat
    assert convex.surface_model == convex.surface.flat_model  # type: ignore[attr-defined]


# --- JSON: exact round trip ------------------------------------------------------------------
def _number_strategy(name: str) -> st.SearchStrategy[float]:
    s = SETTINGS[name]
    lo = 0.0 if not math.isfinite(s.lo) else s.lo
    hi = min(s.hi, 1e6)
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False)


NUMERIC = [n for n, s in SETTINGS.items() if s.kind == "number" and s.group != "gains"]
NUMERIC = [n for n in NUMERIC if n not in ("T", "duration", "max_step")]  # keep runs short


@st.composite
def run_settings(draw: st.DrawFn) -> spec.RunSettings:
    s = PRESETS[draw(st.sampled_from(sorted(PRESETS)))]
    change: dict[str, object] = {}
    if draw(st.booleans()):
        change["friction"] = draw(st.sampled_from(SETTINGS["friction"].choices))
    for name in draw(st.lists(st.sampled_from(NUMERIC), max_size=5, unique=True)):
        change[name] = draw(_number_strategy(name))
    if draw(st.booleans()):
        change["kd"] = draw(st.floats(1e-3, 1e5))
        change["Kp"] = tuple(draw(st.lists(st.floats(1e-3, 1e3), min_size=6, max_size=6)))
    try:
        return with_overrides(s, change)
    except PresetError:  # e.g. mu on a model without one, sag on the sphere
        return s


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(run_settings())
def test_json_round_trip_is_exact(s: spec.RunSettings) -> None:
    text = json.dumps(to_json(s))
    back = from_json(json.loads(text))
    assert back == s
    assert json.dumps(to_json(back)) == text  # bit for bit: every float survives repr


def test_json_refuses_classes_that_are_not_of_the_model() -> None:
    doc = to_json(get_preset("exp1"))
    doc["friction"] = {"type": "os.system", "command": "true"}
    with pytest.raises(PresetError, match="unknown type 'os.system'"):
        from_json(doc)
    doc = to_json(get_preset("exp1"))
    doc["friction"]["colour"] = "red"
    with pytest.raises(PresetError, match="LuGreFriction has no field"):
        from_json(doc)


# --- the timeline: settings at t = 0 and the changes ------------------------------------------
def test_settings_at_gives_what_was_in_force_at_each_time() -> None:
    T = 0.01
    s0 = get_preset("exp1")
    s1 = with_overrides(s0, {"kd": 50.0})
    s2 = with_overrides(s1, {"friction": "coulomb", "mu": 0.3})
    t2 = 290 * T  # 2.9000000000000004 in floating point: a sample time
    run = Timeline(s0).then(100 * T, s1).then(t2, s2).mark(3.5, "pause")
    assert run.settings_at(0.0) == s0
    assert run.settings_at(0.999) == s0
    assert run.settings_at(1.0) == s1  # in force from its own sample on
    assert run.settings_at(2.9) == s2  # 2.9 typed by hand is the sample 290 T
    assert run.settings_at(100.0) == run.final == s2
    assert run.changes[1].fields.keys() == {"friction"}  # the part that changed, not the rest
    shown = run.shown()
    assert shown[0] == (1.0, {"kd": (100.0, 50.0)})
    assert shown[1][0] == t2 and shown[1][1]["mu"] == (0.47, 0.3)
    assert shown[1][1]["friction"] == ("unpolished_finger", "coulomb")
    assert [m.kind for m in run.marks] == ["pause"]
    back = Timeline.from_json(json.loads(json.dumps(run.to_json())))
    assert back == run


def test_a_timeline_only_grows_forward_and_skips_no_op_changes() -> None:
    s0 = get_preset("exp2")
    run = Timeline(s0).then(1.0, with_overrides(s0, {"kd": 10.0}))
    assert run.then(2.0, run.final) is run
    with pytest.raises(PresetError, match="comes before the last one"):
        run.then(0.5, s0)


def test_the_table_covers_every_parameter_a_student_may_set() -> None:
    """Each flat name reads back what it wrote (the getter and the setter are one entry)."""
    base = with_overrides(get_preset("exp1"), {"friction": "lugre"})
    assert isinstance(base.friction, LuGreFriction)
    for name, value in {"mu": 0.2, "mu_s": 0.5, "sigma0": 1e4, "force_noise": 0.3,
                        "encoder_resolution": 1e-4, "joint_viscous": 0.5, "sag": 0.002,
                        "perturbation_frequency": 2.0, "sensor_seed": 7}.items():  # fmt: skip
        assert SETTINGS[name].get(with_overrides(base, {name: value})) == value, name


def test_the_initial_position_error_round_trips_restarts_and_reaches_the_run(
    tmp_path: Path,
) -> None:
    """position_error0 [m] (Remark 3.1's initial condition off the path) is a plant setting:
    read back through JSON and a run's timeline, refused beyond +-0.1 m, a restart when
    changed, and `forcelab run --set position_error0=0.01` starts the run 10 mm off its path."""
    import numpy as np

    from app.cli import main, parse_setting

    exp2 = get_preset("exp2")
    assert exp2.position_error0 == 0.0 and SETTINGS["position_error0"].group == "plant"
    changed = with_overrides(exp2, {"position_error0": 0.01})
    assert diff(exp2, changed) == {"position_error0": (0.0, 0.01)}
    assert spec.restarts(exp2, changed) == ["position_error0"]
    assert from_json(json.loads(json.dumps(to_json(changed)))) == changed
    assert Timeline.from_json(json.loads(json.dumps(Timeline(changed).to_json()))).initial == (
        changed
    )
    with pytest.raises(SettingError, match="position_error0"):
        with_overrides(exp2, {"position_error0": 0.5})
    assert parse_setting("position_error0=0.01") == ("position_error0", 0.01)
    out = tmp_path / "run"
    args = ["run", "exp2", "--set", "position_error0=0.01", "--set", "duration=0.05"]
    assert main([*args, "--out", str(out), "--quiet"]) == 0
    rows = np.genfromtxt(out / "trace.csv", delimiter=",", names=True)
    first = np.array([rows["dx1"][0], rows["dx2"][0], rows["dx3"][0]])
    assert np.linalg.norm(first) == pytest.approx(0.01, rel=1e-3)
