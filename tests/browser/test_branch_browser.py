"""A lecture's Branch in a real browser (app.lab.session.Session.branch).

The teacher (a raw websocket client that types the token in its panel) plays exp1 in a
lecture and pauses it. A viewer's Chromium page presses Branch: its page now shows a sandbox of
its own whose state is the shared run's (the time, the λ chart as the shared run's ended, the
run's preset, paused). The teacher plays on: the page stays at the branch's time. The viewer moves a
gain slider in the branch and plays it: the shared run's gains do not change. One click on
"Back to the lecture" shows the shared run again, its time and its gain.
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest

if not Path("/usr/bin/chromium").exists():
    pytest.skip("Chromium is not installed at /usr/bin/chromium", allow_module_level=True)

from lab_page import (  # noqa: E402
    ARTIFACTS,
    chromium,
    enter,
    live,
    new_page,
    open_lab,
    press_until,
    settled_shot,
    sim_time_shown,
    slider_box,
    wait_until,
)
from playwright.sync_api import Page  # noqa: E402
from raw_client import RawClient  # noqa: E402

from tests.serving import FAST_GRAPHICS, running_server  # noqa: E402
from tests.waiting import wait_for  # noqa: E402

TOKEN = "branch-browser-token-Vd3"


@pytest.fixture(scope="module")
def lecture(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    data = tmp_path_factory.mktemp("forcelab-branch")
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    with (
        open(ARTIFACTS / "server-branch.log", "w") as log,
        running_server(
            data, ("--lecture", "--teacher-token", TOKEN, *FAST_GRAPHICS), log=log
        ) as url,
    ):
        yield url


#: The last point of the live λ chart (the plots' panel, uPlot): [t, λ] as the page draws it.
LAST_FORCE_JS = """() => {
  for (const {chart} of Object.values(window.__viserTestpoints?.uplots ?? {})) {
    const title = chart.root.querySelector('.u-title')?.textContent ?? '';
    const i = chart.series.findIndex((s) => s.label === 'λ [N]');
    if (!title.startsWith('contact force') || i < 0 || chart.root.offsetParent === null) continue;
    const x = chart.data[0] ?? [], y = chart.data[i] ?? [];
    for (let k = y.length - 1; k >= 0; k--) {
      if (y[k] !== null && Number.isFinite(y[k])) return [x[k], y[k]];
    }
  }
  return null;
}"""


CHART_TITLES_JS = """() => Object.values(window.__viserTestpoints?.uplots ?? {}).map(({chart}) =>
  [chart.root.querySelector('.u-title')?.textContent, chart.series.map((s) => s.label)])"""


def shown_force(page: Page) -> tuple[float, float] | None:
    """(t, λ) of the newest point of the page's λ chart (None: not drawn yet)."""
    got = page.evaluate(LAST_FORCE_JS)
    return (float(got[0]), float(got[1])) if got else None


def status_line(page: Page) -> str:
    return page.locator("p", has_text="real-time factor").first.inner_text()


def become_teacher(raw: RawClient, tries: int = 5) -> None:
    """Type the token in the raw client's panel and press "I am the teacher", as a page does;
    again if the click reached the server before the typed value (viser may handle the two
    messages in either order; an empty box makes the click do nothing)."""
    for _ in range(tries):
        raw.set_label("Teacher token", TOKEN)
        raw.click_label("I am the teacher")
        try:
            wait_for(lambda: any("you are the teacher" in c for c in raw.contents), timeout=5.0)
            return
        except AssertionError:
            continue
    pytest.fail(f"the teacher's client did not become the teacher in {tries} tries")


def gain_box(page: Page, symbol: str) -> str:
    box = page.locator(".mantine-Flex-root", has=page.get_by_text(symbol, exact=True)).last
    return box.locator("input").input_value()


@pytest.mark.slow
def test_a_viewer_branches_tries_a_gain_and_goes_back_in_one_click(lecture: str) -> None:
    server = lecture
    ws_url = re.sub(r"^http", "ws", server) + "/lab"
    teacher: RawClient | None = None
    with chromium() as browser, httpx.Client(base_url=server, timeout=10.0) as api:
        try:
            page = new_page(browser)
            open_lab(page, api, server)
            # the teacher: types the token in its own panel, plays exp1 a while, pauses
            teacher = RawClient(ws_url, read_gui=True)
            wait_until("the teacher's panel", lambda: teacher.uuid_of("I am the teacher"))
            become_teacher(teacher)
            teacher.click_label("Play")
            wait_until("the shared run to play", lambda: live(api)["t"] > 0.6, 60.0)
            teacher.click_label("Pause")
            shared = wait_until("it to pause", lambda: (s := live(api))["status"] == "paused" and s)
            t0, lam0, xi2 = shared["t"], shared["lam"], shared["gains"]["xi2"]
            wait_until("the viewer's page to show it", lambda: sim_time_shown(page) == round(t0, 3))
            last = wait_until(  # the λ chart's newest point: the last sample recorded
                "the λ chart to end at the paused time",
                lambda: (f := shown_force(page)) and abs(f[0] - t0) < 1e-9 and f,
                30.0,
                explain=lambda: (shown_force(page), t0, page.evaluate(CHART_TITLES_JS)),
            )
            assert page.get_by_role("button", name="Play", exact=True).is_disabled()

            # Branch: a sandbox of the viewer's own, from the shared run as it stands
            page.get_by_text("Branch", exact=True).first.click()  # its folder opens
            press_until(page, "Branch", lambda: page.get_by_text("Your branch").count() > 0)
            note = page.locator("p", has_text="Your branch").first.inner_text()
            assert f"at t = {t0:.3f} s" in note, note
            status = status_line(page)
            assert "exp1" in status and "paused" in status, status
            assert sim_time_shown(page) == round(t0, 3)
            # the page's λ chart is the branch's recording, which is the shared run's so far
            assert shown_force(page) == last, (shown_force(page), last, lam0)
            assert page.get_by_role("button", name="Play", exact=True).is_enabled()
            assert page.get_by_role("button", name="Back to the lecture").is_visible()
            page.screenshot(path=ARTIFACTS / "lecture-branch.png")

            # the teacher plays on: the branch stays where it was taken
            teacher.click_label("Play")
            wait_until("the shared run to go on", lambda: live(api)["t"] > t0 + 0.3, 60.0)
            assert sim_time_shown(page) == round(t0, 3)

            # the viewer moves a gain slider in the branch and plays it; the shared run's gain
            # does not move
            page.get_by_text("Gains", exact=True).first.click()
            enter(slider_box(page, "log₁₀ ξ₂"), "-2.5")
            wait_until(
                "the branch's ξ₂ to change",
                lambda: float(gain_box(page, "ξ₂") or "nan") == pytest.approx(10**-2.5, rel=1e-3),
            )
            assert live(api)["gains"]["xi2"] == xi2
            press_until(page, "Play", lambda: sim_time_shown(page) > t0 + 0.05)
            assert live(api)["gains"]["xi2"] == xi2 and xi2 != pytest.approx(10**-2.5, rel=1e-3)
            # (at 1x a page's actions may take the branch's run to its end at 10 s meanwhile)
            press_until(page, "Pause", lambda: re.search(r"paused|finished", status_line(page)))
            settled_shot(page, "lecture-branch-gain.png", scene=False)

            # one click: back on the shared run, its time and its gain
            press_until(
                page,
                "Back to the lecture",
                lambda: page.get_by_text("Back on the lecture's shared run").count() > 0,
            )
            wait_until(
                "the page to follow the shared run",
                lambda: (
                    abs(sim_time_shown(page) - live(api)["t"]) < 0.5
                    and sim_time_shown(page) > t0 + 0.3
                ),
                30.0,
            )
            wait_until(
                "the shared run's ξ₂ shown again",
                lambda: float(gain_box(page, "ξ₂") or "nan") == pytest.approx(xi2, rel=1e-3),
            )
            wait_until(
                "the loop controls to be the teacher's again",
                lambda: page.get_by_role("button", name="Play", exact=True).is_disabled(),
            )
            assert page.get_by_role("button", name="Branch", exact=True).is_visible()
            page.screenshot(path=ARTIFACTS / "lecture-branch-back.png")
        except BaseException:
            ARTIFACTS.mkdir(parents=True, exist_ok=True)
            for i, pg in enumerate(browser.contexts[0].pages if browser.contexts else []):
                pg.screenshot(path=ARTIFACTS / f"lecture-branch-failure-{i}.png", full_page=True)
            raise
        finally:
            if teacher is not None:
                teacher.close()
