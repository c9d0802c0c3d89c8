"""The one engine (sim/engine/loop.py): settings in, changes between samples, sensors, reset."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from sim.engine.loop import Engine, RestartNeeded
from sim.engine.sensors import Sensors
from sim.engine.trace import Recorder
from sim.experiments import get_preset, with_overrides
from sim.model.friction import LuGreFriction


@pytest.fixture(scope="module")
def exp2():  # type: ignore[no-untyped-def]
    # the printed gains on the preset's plausible plant, started at rest (they finish there)
    return with_overrides(get_preset("exp2"), {"duration": 0.3})


def test_chunking_does_not_change_the_run(exp2) -> None:  # type: ignore[no-untyped-def]
    a, b = Engine(exp2), Engine(exp2)
    ra, rb = Recorder(30), Recorder(30)
    a.advance(30, ra)
    for n in (1, 2, 3, 4, 20):
        b.advance(n, rb)
    for key in ra.data:
        np.testing.assert_array_equal(ra.trimmed()[key], rb.trimmed()[key], err_msg=key)


def test_reset_repeats_the_run_and_restart_fields_are_refused(exp2) -> None:  # type: ignore[no-untyped-def]
    e = Engine(exp2)
    r1, r2 = Recorder(20), Recorder(20)
    e.advance(20, r1)
    e.reset()
    assert e.k == 0 and e.output() is None
    e.advance(20, r2)
    np.testing.assert_array_equal(r1.trimmed()["V"], r2.trimmed()["V"])
    for field, value in (
        ("T", 0.005), ("q_guess", (0.0,) * 6), ("task", get_preset("exp4").task),
        ("velocity", "difference"), ("quaternion_hemisphere", "free"),
    ):  # fmt: skip
        with pytest.raises(RestartNeeded, match=field):
            e.apply(replace(exp2, **{field: value}))
    assert e.settings is exp2


def test_the_velocity_and_hemisphere_settings_reach_the_compiled_loop(exp2) -> None:  # type: ignore[no-untyped-def]
    """velocity = "difference": no observer in the run, z = 0 at every sample (eq. 13), and a
    run that differs from the observer's. quaternion_hemisphere = "free" with the tool turned
    by -3 rad about the normal: the controller's eta is negative from the first sample and the
    error angle grows past its start (the long way round), while the lab's eta >= 0 shrinks it;
    turned by +3 rad, Shepperd's sign is eta > 0 already and the two runs are the same."""
    plain, diff = Recorder(30), Recorder(30)
    Engine(exp2).advance(30, plain)
    Engine(replace(exp2, velocity="difference")).advance(30, diff)
    assert np.abs(plain.trimmed()["z"]).max() > 0 and np.abs(diff.trimmed()["z"]).max() == 0
    assert np.abs(plain.trimmed()["V"] - diff.trimmed()["V"]).max() > 1e-6
    sec5 = with_overrides(get_preset("sec5"), {"k_eps": 1.0})
    runs = {}
    for e0 in (-3.0, 3.0):
        for h in ("positive", "free"):
            rec = Recorder(1000)
            Engine(replace(sec5, orientation_error0=e0, quaternion_hemisphere=h)).advance(1000, rec)
            runs[e0, h] = rec.trimmed()
    free, lab = runs[-3.0, "free"], runs[-3.0, "positive"]
    assert free["eta"].max() < 0 and lab["eta"].min() > 0
    assert free["orient_err"][-1] > 3.0 + 0.03 > 3.0 - 0.03 > lab["orient_err"][-1]
    for key in ("V", "eta", "orient_err"):
        np.testing.assert_array_equal(runs[3.0, "free"][key], runs[3.0, "positive"][key])


def test_a_friction_change_acts_from_the_next_sample(exp2) -> None:  # type: ignore[no-untyped-def]
    """Until the change both runs are the same; from the sample after it they differ, and the
    LuGre state starts from zero deflection (its initial state)."""
    a, b = Engine(exp2), Engine(exp2)
    ra, rb = Recorder(30), Recorder(30)
    a.advance(10, ra)
    b.advance(10, rb)
    assert b.apply(replace(exp2, friction=LuGreFriction())) == ("friction",)
    np.testing.assert_array_equal(b.w, 0.0)
    a.advance(20, ra)
    b.advance(20, rb)
    fa, fb = ra.trimmed()["f_f"], rb.trimmed()["f_f"]
    np.testing.assert_array_equal(fa[:11], fb[:11])  # sample 10 is recorded before its step
    assert np.abs(fa[12:] - fb[12:]).max() > 1e-3


def test_the_sensors_noise_is_seeded_and_scaled(exp2) -> None:  # type: ignore[no-untyped-def]
    """lambda as measured = the plant's lambda + force_noise n_k, n_k from the seeded generator:
    the same seed gives the same run, and the measured minus true force has the set spread."""
    noisy = replace(exp2, sensors=Sensors(force_noise=0.5, seed=11))
    e = Engine(noisy)
    rec = Recorder(200)
    diffs = []
    for _ in range(200):
        lam_true = e.plant_state().lam
        e.advance(1, rec)
        diffs.append(rec.data["lambda"][rec.k - 1] - lam_true)
    z = np.random.default_rng(11).standard_normal(200)
    np.testing.assert_allclose(diffs, 0.5 * z, rtol=1e-9, atol=1e-9)
    again = Engine(noisy)
    rec2 = Recorder(200)
    again.advance(200, rec2)
    np.testing.assert_array_equal(rec.trimmed()["lambda"], rec2.trimmed()["lambda"])


def test_plant_state_and_output_are_copies(exp2) -> None:  # type: ignore[no-untyped-def]
    e = Engine(exp2)
    rec = Recorder(5)
    e.advance(5, rec)
    s, out = e.plant_state(), e.output()
    assert out is not None
    s.q[:] = 0.0
    out.V[:] = 0.0
    assert np.abs(e.q).max() > 0 and np.abs(e.output().V).max() > 0  # type: ignore[union-attr]
    np.testing.assert_array_equal(e.output().x[:3], rec.data["p"][4])  # type: ignore[union-attr]
    assert e.plant_state().t == pytest.approx(5 * exp2.T)  # the state the next sample measures
