"""The Sliding mode tab in a replay (issue 18 item 2): a replayed run shows s, s_d, s1, sigma and
the phase portrait from its recorded columns, by the same views as the live run
(app.ui.sliding_plots fed by app.runs.replay.StoredRun.sliding); a run of the model-based
baseline, which records them NaN, says they are not recorded for this controller.

The page is a real viser client (tests/browser/raw_client.py): it ticks "Show sliding-mode
plots", Steps the live run, Loads a stored run, moves the replay's time slider and goes Back to
live, as a page does."""

from __future__ import annotations

import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from app.lab.live import LiveRun
from app.lab.session import Session
from app.lab.viser_lab import Lab
from app.runs.jobs import RunExecutor
from app.runs.store import RunStore
from tests.browser.raw_client import RawClient
from tests.waiting import wait_for

#: exp1 samples recorded (T = 10 ms: 0.8 s); the replay is looked at t = 0.5 s (sample 50).
SAMPLES, AT = 80, 0.5
#: samples the live run is stepped (the Step button) before the replays
LIVE_STEPS = 4


@pytest.fixture
def page(tmp_path: Path) -> Iterator[tuple[Session, RawClient, RunExecutor]]:
    store = RunStore(tmp_path)
    executor = RunExecutor(store)
    lab = Lab(executor)
    lab.expect("p", "00000000000000a1", "127.0.0.1", False)
    raw = RawClient(f"ws://127.0.0.1:{lab.port}/?ticket=p")
    try:
        wait_for(lambda: lab.session_count == 1)
        yield lab.session_list()[0], raw, executor
    finally:
        raw.close()
        lab.stop()


def _stored(executor: RunExecutor, controller: str) -> tuple[str, dict[str, np.ndarray]]:
    live = LiveRun("exp1", controller=controller)
    live.advance(SAMPLES)
    trace = live.trace()
    run = executor.save_live(trace, owner="00000000000000a1")
    wait_for(lambda: (r := executor.store.get(run)) is not None and r.status == "done")
    return run, trace.data


def _load(raw: RawClient, session: Session, run_id: str) -> None:
    """Choose `run_id` in the Stored run dropdown and press Load, as a page does."""
    replay = session.replay
    label = next(k for k, v in replay.runs.items() if v == run_id)
    # the page can choose only what its dropdown offers: the options come just after the
    # panel's list of runs (refresh_list), and a value sent before them is refused
    wait_for(lambda: label in replay.run.options)
    raw.update(replay.run, value=label)
    wait_for(
        lambda: replay.run.value == label,
        explain=lambda: (label, replay.run.value, replay.run.options, dict(replay.runs)),
    )
    raw.click(replay.load)


def _live_view(session: Session) -> tuple[Any, ...]:
    """What the Sliding mode tab must show of the live run: its latest snapshot's window."""
    snap = session.slot.latest()
    assert snap is not None and snap.sliding is not None
    w = snap.sliding
    return (w.t, 1e3 * w.series["s"][:, 0], 1e3 * w.series["s_d"][:, 0])


def _shows(plot: Any, expected: tuple[Any, ...]) -> bool:
    got = plot.data
    return len(got) == len(expected) and all(
        np.array_equal(np.asarray(a), np.asarray(b)) for a, b in zip(got, expected, strict=True)
    )


def test_a_replay_shows_the_recorded_sliding_variables_and_says_when_there_are_none(
    page: tuple[Session, RawClient, RunExecutor],
) -> None:
    session, raw, executor = page
    sliding, replay = session.panel.sliding, session.replay
    paper, data = _stored(executor, "paper")
    baseline, _ = _stored(executor, "model_based")
    raw.update(sliding.enabled, value=True)
    wait_for(lambda: sliding.enabled.value)
    # the live run (exp1, the paper's controller) a few samples in: its own sliding views
    for _ in range(LIVE_STEPS):
        raw.click(session.panel.step)
        time.sleep(0.05)
    wait_for(lambda: (s := session.slot.latest()) is not None and s.k == LIVE_STEPS)
    wait_for(lambda: f"last **{LIVE_STEPS} samples**" in sliding.note.content)
    live = _live_view(session)
    assert _shows(sliding.plot_s, live) and "Replay of run" not in sliding.note.content
    # Load the paper's run, the time slider at AT: the tab shows that run's samples up to AT
    raw.click(replay.refresh)
    wait_for(lambda: {paper, baseline} <= set(replay.runs.values()))
    _load(raw, session, paper)
    wait_for(lambda: f"{paper}** at t = 0.000 s" in sliding.note.content)
    raw.update(replay.time, value=AT)
    k = int(np.argmin(np.abs(data["t"] - AT)))  # the cursor's sample: the window ends there
    wait_for(lambda: f"{paper}** at t = {AT:.3f} s" in sliding.note.content)
    expected = (data["t"][: k + 1], 1e3 * data["s"][: k + 1, 0], 1e3 * data["s_d"][: k + 1, 0])
    assert _shows(sliding.plot_s, expected)  # every recorded sample up to t; axis 1: x, mm/s
    s1 = 1e3 * data["s1"][: k + 1, 0]
    assert np.isfinite(s1).all() and np.any(s1 != 0.0)
    np.testing.assert_array_equal(sliding.plot_s1.data[1], s1)
    np.testing.assert_array_equal(sliding.plot_sigma.data[1], data["sigma"][: k + 1, 0])
    xb = 1e3 * (data["dx"][: k + 1, 0] - data["z"][: k + 1, 0])  # x_bar = xhat - x_a (eq. 14)
    np.testing.assert_array_equal(sliding.plot_phase.data[0], np.sort(xb))
    assert all(p.visible for p in sliding.plots)
    assert f"the last **{k + 1} samples**" in sliding.note.content
    # the baseline has no sliding variable: said so, and no chart of stale samples
    _load(raw, session, baseline)
    wait_for(lambda: f"{baseline}** at t = 0.000 s" in sliding.note.content)  # a new run: t = 0
    assert "fewer than 2 samples" in sliding.note.content
    raw.update(replay.time, value=AT)
    wait_for(lambda: "not recorded for this controller" in sliding.note.content)
    assert baseline in sliding.note.content and not any(p.visible for p in sliding.plots)
    # Back to live: the live run's views again, as they were before the replay
    raw.click(replay.back)
    wait_for(lambda: not replay.active)
    wait_for(lambda: f"last **{LIVE_STEPS} samples**" in sliding.note.content)
    assert "Replay of run" not in sliding.note.content
    assert _shows(sliding.plot_s, live) and all(p.visible for p in sliding.plots)
