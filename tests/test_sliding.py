"""The recorded sliding-mode variables (s, s_d, s1, sigma; x_bar and its rate) and their metrics.

The engine's row (sim/engine/loop.py) records what the kernel computed at each sample; the
oracle (tests/control_oracle.py, eqs. 12-45 in numpy) is fed the same measured q and lambda
(ideal sensors: the recorded q and lambda are what the controller read) and must give the same
values sample by sample. They differ only by rounding (pinocchio's kinematics against the
kernel's, carried through the integrals of eqs. 23, 24 and 31): 1e-9 of each signal's largest
value over the run.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.engine.loop import Engine
from sim.engine.trace import ADDED_COLUMNS, VECTOR_COLUMNS, Recorder, complete_columns
from sim.experiments import get_preset, with_overrides
from sim.model.robot import RobotKinematics
from sim.study.metrics import METRICS, window_metrics
from tests.control_oracle import OracleObserver

#: what the trace records (or gives: x_bar = dx - z, its rate dxdot - zdot), by the oracle's
#: names
RECORDED = ("s", "s_d", "s1", "sigma", "x_bar", "x_bar_dot")


def recorded(data: dict[str, np.ndarray], key: str) -> np.ndarray:
    if key == "x_bar":  # xhat - x_a = (x - x_a) - (x - xhat), eqs. (12)-(14)
        return data["dx"] - data["z"]
    if key == "x_bar_dot":  # xhat_dot - xa_dot, from the true velocity's two differences
        return data["dxdot"] - data["zdot"]
    return data[key]


@pytest.mark.parametrize(("preset_name", "n"), [("sec5", 400), ("exp2", 150)])
def test_the_recorded_sliding_variables_are_the_oracles(preset_name: str, n: int) -> None:
    preset = with_overrides(get_preset(preset_name), {"duration": n * get_preset(preset_name).T})
    engine = Engine(preset, "paper")
    rec = Recorder(n)
    engine.advance(n, rec)
    data = rec.trimmed()
    kin = RobotKinematics(engine.robot)
    oracle = OracleObserver(
        kin, preset.surface_model, preset.gains, preset.T, engine.chain.volt_per_torque
    )
    oracle.st.sigma = np.array(engine.initial.sigma_array, dtype=float)  # sigma(0), the start
    got: dict[str, list[np.ndarray]] = {k: [] for k in RECORDED}
    for k in range(n):
        t = float(data["t"][k])
        b = oracle.step(t, data["q"][k], float(data["lambda"][k]), preset.task(t))
        for key in RECORDED:
            got[key].append(np.asarray(b[key], dtype=float))
    for key in RECORDED:
        ref = np.array(got[key])
        # s_d and s1 are parts of s (eq. 32): their rounding is that of s
        scale = float(np.max(np.abs(got["s" if key in ("s_d", "s1") else key])))
        assert scale > 0.0, key
        np.testing.assert_allclose(recorded(data, key), ref, rtol=0, atol=1e-9 * scale, err_msg=key)
    # the stages hang together: s1 = s - s_d (eq. 32), s_d(0) = s(0) (eq. 30)
    np.testing.assert_allclose(data["s_d"][0], data["s"][0], rtol=1e-12)
    np.testing.assert_allclose(
        data["s1"], data["s"] - data["s_d"], atol=1e-12 * np.abs(data["s"]).max()
    )
    # sigma integrates K_beta s1 + sign(s1) by forward Euler (eq. 31)
    kb = preset.gains.vec("k_beta")
    step = preset.T * (kb * data["s1"][:-1] + np.sign(data["s1"][:-1]))
    np.testing.assert_allclose(np.diff(data["sigma"], axis=0), step, rtol=1e-9, atol=1e-12)


def test_the_model_based_baseline_records_no_sliding_variable() -> None:
    preset = with_overrides(get_preset("exp2"), {"duration": 0.05})
    engine = Engine(preset, "model_based")
    rec = Recorder(5)
    engine.advance(5, rec)
    data = rec.trimmed()
    for key in ADDED_COLUMNS:
        assert np.all(np.isnan(data[key])), key
    assert math.isnan(window_metrics(data)["s1_sign_changes_rate"])


def _synthetic(n: int, T: float, s1_first: np.ndarray) -> dict[str, np.ndarray]:
    t = np.arange(n) * T
    data = {"t": t, "lambda": np.zeros(n), "lambda_d": np.zeros(n), "orient_err": np.zeros(n),
            "phi": np.zeros(n)}  # fmt: skip
    for key, cols in VECTOR_COLUMNS.items():
        data[key] = np.zeros((n, len(cols)))
    data["s1"][:, 0] = s1_first
    data["s1"][:, 1:3] = 1.0  # no sign change on axes 2 and 3
    data["sigma"][:, 0] = 0.002  # [s]
    data["V"][:, 0] = np.arange(n) * 1e-3  # V rises 1 mV per sample
    return data


def test_the_chattering_metrics_count_what_they_say() -> None:
    T, n = 1e-3, 1000  # one second
    t = np.arange(n) * T
    s1 = np.sin(2 * np.pi * 7.0 * t + 0.3)  # 14 sign changes per second
    m = window_metrics(_synthetic(n, T, s1))
    assert m["s1_sign_changes_rate"] == pytest.approx(14.0 / 3.0, rel=1e-12)  # mean of 3 axes
    assert m["rms_s1"] == pytest.approx(1e3 * math.sqrt(np.mean(s1**2) + 2.0), rel=1e-12)
    assert m["rms_sigma"] == pytest.approx(0.002, rel=1e-12)
    assert m["rms_dV"] == pytest.approx(1.0, rel=1e-9)  # [mV]
    # switching at every sample: 1/T per second on that axis
    alt = np.where(np.arange(n) % 2 == 0, 1.0, -1.0)
    assert window_metrics(_synthetic(n, T, alt))["s1_sign_changes_rate"] == pytest.approx(
        (n - 1) / (n * T) / 3.0
    )
    for name in ("s1_sign_changes_rate", "rms_s1", "rms_sigma", "rms_dV"):
        assert name in METRICS


def test_a_trace_recorded_before_the_sliding_columns_reads_them_nan() -> None:
    data = _synthetic(10, 1e-3, np.ones(10))
    old = {k: v for k, v in data.items() if k not in ADDED_COLUMNS}
    full = complete_columns(old)
    for key in ADDED_COLUMNS:
        assert full[key].shape == (10, 6) and np.all(np.isnan(full[key]))
    assert math.isnan(window_metrics(full)["s1_sign_changes_rate"])


def test_the_live_snapshot_carries_every_sample_of_the_last_ones() -> None:
    """app.lab.sliding: the sliding views are never decimated (sign(s1) switches from one
    sample to the next): every one of the last SLIDING_SAMPLES, newest last, read-only."""
    from app.lab.live import LiveRun
    from app.lab.sliding import SLIDING_SAMPLES
    from app.lab.snapshot import make_snapshot
    from app.ui.sliding_plots import sign_changes

    live = LiveRun("sec5")
    live.advance(1)
    assert make_snapshot(live, seq=1, status="paused", speed=1.0, rate=None).sliding is None
    live.advance(9 * SLIDING_SAMPLES - 1)  # to t = 0.9 s: axis 1 slides from about 0.7 s
    w = make_snapshot(live, seq=2, status="paused", speed=1.0, rate=None).sliding
    assert w is not None and len(w.t) == SLIDING_SAMPLES
    d = live.recorder.data
    k = live.recorder.k
    np.testing.assert_array_equal(w.t, d["t"][k - SLIDING_SAMPLES : k])
    np.testing.assert_array_equal(w.series["s1"], d["s1"][k - SLIDING_SAMPLES : k])
    np.testing.assert_array_equal(w.lambda_x, live.gains.vec("lambda_x"))
    with pytest.raises(ValueError):
        w.series["sigma"][0, 0] = 0.0
    # the panel's count is the metric's: sign changes of s1 on one axis
    s1 = w.series["s1"][:, 0]
    last = {key: arr[k - SLIDING_SAMPLES : k] for key, arr in d.items()}
    last["s1"] = np.repeat(s1[:, None], 6, axis=1)  # that axis on all three position axes
    m = window_metrics(last)
    assert sign_changes(s1) > 10  # sec5 slides on axis 1 by then (lesson 9)
    assert m["s1_sign_changes_rate"] * SLIDING_SAMPLES * live.T == pytest.approx(sign_changes(s1))
