"""A lecture's branch: a run that goes on from another run's state (Engine.capture/restore,
LiveRun.capture/branched). The branched run's next sample is the shared run's next sample."""

from __future__ import annotations

import numpy as np
import pytest

from app.lab.live import LiveRun
from sim.engine.trace import O_LAMBDA, OUT

#: Both runs step the same compiled kernels from the same copied state, so they agree to
#: round-off; 1e-12 relative (plus 1e-12 absolute for columns near zero) is a few ulps of the
#: largest values (|V| ~ 10 V, lambda ~ 20 N), far below any physical effect (the encoder
#: resolution is 1e-4 rad, the force noise 0.2 N): a state not copied moves q, lambda and V at
#: the first sample by orders of magnitude more.
RTOL = ATOL = 1e-12


def _shared(samples: int) -> LiveRun:
    """exp1 with every sensor memory in use (noise, filter, delay, quantisation), changed
    during the run so that the timeline has a change and the sensors resumed."""
    live = LiveRun("exp1")
    live.advance(20)
    live.change(
        {"force_noise": 0.2, "force_filter": 0.02, "sensor_delay": 2, "encoder_resolution": 1e-4}
    )
    live.change({"k_beta": 0.02})
    live.advance(samples - 20)
    return live


def test_a_branch_goes_on_with_the_shared_runs_next_sample() -> None:
    shared = _shared(57)
    state = shared.capture()
    branch = LiveRun.branched(state)
    assert branch.k == shared.k == 57 and branch.t == pytest.approx(shared.t)
    assert branch.settings == shared.settings  # the settings in force, changes included
    assert branch.timeline == shared.timeline
    a, b = shared.engine.plant_state(), branch.engine.plant_state()
    for name in ("q", "dq"):
        np.testing.assert_allclose(getattr(b, name), getattr(a, name), rtol=RTOL, atol=ATOL)
    # the recording so far is the shared run's; then both go on, each in its own chunks
    np.testing.assert_array_equal(branch.recorder.table[:57], shared.recorder.table[:57])
    shared.advance(30)
    for n in (1, 4, 25):
        branch.advance(n)
    rows_a = shared.recorder.table[57:87]
    rows_b = branch.recorder.table[57:87]
    assert np.isfinite(rows_a).all()
    np.testing.assert_allclose(rows_b, rows_a, rtol=RTOL, atol=ATOL)
    # the first sample of the branch: what the sensors measured and what the controller sent
    c, width = OUT["V"]
    np.testing.assert_allclose(rows_b[0, c : c + width], rows_a[0, c : c + width], rtol=RTOL)
    assert rows_b[0, O_LAMBDA] == pytest.approx(rows_a[0, O_LAMBDA], rel=RTOL)
    # the branch's trace says where it came from; the shared run is untouched by it
    assert [e.kind for e in branch.events][-1] == "branch"
    assert "branch" not in [e.kind for e in shared.events]


def test_the_branch_is_a_copy_the_shared_run_does_not_move_it() -> None:
    shared = _shared(40)
    branch = LiveRun.branched(shared.capture())
    before = branch.engine.plant_state().q.copy()
    shared.advance(50)  # the shared run goes on; the branch stays where it was taken
    np.testing.assert_array_equal(branch.engine.plant_state().q, before)
    branch.change({"k_beta": 0.03})  # and a change in the branch is the branch's only
    assert shared.settings.gains.k_beta != branch.settings.gains.k_beta


def test_a_branch_keeps_the_schedule_where_the_shared_run_is() -> None:
    """A schedule's events before the branch are in force, not applied again; the later ones
    act at their sample in the branch as in the shared run (sim.spec.Scheduled)."""
    shared = LiveRun("exp1")
    shared.change({"schedule": "0.2: k_beta=0.02; 0.6: k_beta=0.03"})
    shared.advance(30)  # t = 0.3 s at T = 10 ms: the first event (k = 20) has acted
    assert np.allclose(shared.settings.gains.k_beta, 0.02)
    shared.change({"k_beta": 0.05})  # the teacher's own change after it: kept in the branch
    shared.advance(10)
    branch = LiveRun.branched(shared.capture())
    branch.advance(1)
    assert np.allclose(branch.settings.gains.k_beta, 0.05)  # the first event did not act again
    branch.advance(39)
    shared.advance(40)
    assert branch.settings.gains.k_beta == shared.settings.gains.k_beta
    assert np.allclose(shared.settings.gains.k_beta, 0.03)
    kinds = [[e.kind for e in run.events if e.kind == "schedule"] for run in (shared, branch)]
    assert kinds[0] == kinds[1] and len(kinds[0]) == 2
    np.testing.assert_allclose(
        branch.recorder.table[40:80], shared.recorder.table[40:80], rtol=RTOL, atol=ATOL
    )


def test_a_run_of_a_controller_of_ones_own_is_not_branched() -> None:
    """Its memory (observer, integrals) lives in its sandbox process, which Engine.capture does
    not reach: a branch would start it afresh and differ from the shared run at once."""
    from dataclasses import replace

    from sim.spec import PresetError

    state = _shared(25).capture()
    own = replace(state, preset=replace(state.preset, controller="user:mine.py:Mine@0123456789ab"))
    with pytest.raises(PresetError, match="cannot be branched"):
        LiveRun.branched(own)
