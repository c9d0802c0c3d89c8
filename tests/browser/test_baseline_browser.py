"""The lab's Baseline form, in Chromium: the computed-torque baseline's gains and the model it
believes are settings (sim.spec's mb_* names, issue 20), so the panel reaches them. A student
picks the controller model_based, types k_x = 10000 and its model error, and the live run logs
the change. The page is shot at 1366x768.
"""

from __future__ import annotations

from pathlib import Path

import httpx
import pytest

if not Path("/usr/bin/chromium").exists():
    pytest.skip("Chromium is not installed at /usr/bin/chromium", allow_module_level=True)

from lab_page import (  # noqa: E402
    ARTIFACTS,
    choose,
    chromium,
    enter,
    live,
    new_page,
    open_lab,
    wait_until,
)

from tests.serving import TEACHER_HEADERS  # noqa: E402


def logged(api: httpx.Client, name: str, value: object) -> bool:
    return any(e["detail"].get(name) == value for e in live(api)["events"])


def test_the_baseline_form_sets_its_gains_and_model(server: str) -> None:
    with (
        chromium() as browser,
        httpx.Client(base_url=server, timeout=30.0, headers=TEACHER_HEADERS) as api,
    ):
        page = new_page(browser)
        open_lab(page, api, server)
        choose(page, "Controller", "model_based", exact=False)
        wait_until("the baseline's run", lambda: live(api)["controller"] == "model_based", 60)
        box = page.get_by_label("k_x [1/s^2]", exact=True)
        box.scroll_into_view_if_needed()
        enter(box, "10000")
        wait_until("k_x = 10000 in force", lambda: logged(api, "mb_kx", 10000.0), 60)
        enter(page.get_by_label("mass and inertia factor", exact=True), "1.5")
        wait_until("the model error in force", lambda: logged(api, "mb_mass_scale", 1.5), 60)
        ARTIFACTS.mkdir(parents=True, exist_ok=True)
        page.screenshot(path=str(ARTIFACTS / "lab-baseline-1366.png"))
