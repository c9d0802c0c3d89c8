"""Measure (slow, opt-in): the real-time factor the live loop holds with sec5 (T = 0.1 ms) while
one Chromium page renders the scene and the plots. Writes tmp/artifacts/rtf_sec5.json.

    ./run-tests -m slow tests/browser/test_lab_rtf.py -s

The factor is read two ways: the worker's own meter (simulated over wall seconds in its last
second, GET /api/live) and the simulated time advanced between two reads of /api/live divided
by the wall time between them.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import httpx
import pytest

if not Path("/usr/bin/chromium").exists():
    pytest.skip("Chromium is not installed at /usr/bin/chromium", allow_module_level=True)

from lab_page import (  # noqa: E402
    ARTIFACTS,
    MIN_SCENE_STD,
    SCENE_TIMEOUT,
    chromium,
    live,
    new_page,
    scene_shot,
    wait_until,
)

from tests.serving import TEACHER_HEADERS  # noqa: E402

MEASURE_SECONDS = float(os.environ.get("FORCELAB_RTF_SECONDS", "30"))


@pytest.mark.slow
def test_real_time_factor_of_sec5_with_one_page(server: str) -> None:

    with (
        chromium() as browser,
        httpx.Client(base_url=server, timeout=10.0, headers=TEACHER_HEADERS) as api,
    ):
        page = new_page(browser)
        page.goto(f"{server}/lab/")
        wait_until("the live session", lambda: api.get("/api/live").json(), 60.0)
        wait_until("the scene", lambda: scene_shot(page).std() > MIN_SCENE_STD, SCENE_TIMEOUT)
        page.get_by_label("Preset", exact=True).click()
        page.get_by_role("option", name="sec5").click()
        wait_until("sec5", lambda: live(api)["preset"] == "sec5")
        page.get_by_role("button", name="Play").click()
        wait_until("playing", lambda: live(api)["status"] == "playing")
        time.sleep(3.0)  # past the start
        meter, reads = [], []
        start = time.monotonic()
        while time.monotonic() - start < MEASURE_SECONDS:
            s = live(api)
            reads.append((time.monotonic(), s["t"]))
            if s["real_time_factor"] is not None:
                meter.append(s["real_time_factor"])
            time.sleep(1.0)
        scene_shot(page, "lab-sec5.png")
        (w0, t0), (w1, t1) = reads[0], reads[-1]
        overall = (t1 - t0) / (w1 - w0)
        result = {
            "preset": "sec5",
            "T": 1e-4,
            "asked": 1.0,
            "wall_seconds": w1 - w0,
            "simulated_seconds": t1 - t0,
            "real_time_factor": overall,
            "meter_min": min(meter),
            "meter_max": max(meter),
            "meter_mean": sum(meter) / len(meter),
            "status_at_end": live(api)["status"],
        }
        ARTIFACTS.mkdir(parents=True, exist_ok=True)
        (ARTIFACTS / "rtf_sec5.json").write_text(json.dumps(result, indent=2) + "\n")
        print(json.dumps(result, indent=2))
        assert overall > 0.0
