"""The 3D scene at a laptop's 1366x768, in Chromium: Play frames the contact (the close-up that
follows the tool), Overview goes back, projector mode makes the labels, arrows and the plots'
lines and type larger. The shots (overview, close-up, projector) are saved under
tmp/artifacts/scene-*.png (or $FORCELAB_ARTIFACTS) to be looked at: the contact, the arrows and
the labels must be readable and the labels must not cover the tool.

Every wait is on content: the server's state (GET /api/live), the camera's distance from the
tool in the page (three.js), the scene's props as the client holds them.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import httpx
import pytest

if not Path("/usr/bin/chromium").exists():
    pytest.skip("Chromium is not installed at /usr/bin/chromium", allow_module_level=True)

from lab_page import (  # noqa: E402
    ARTIFACTS,
    chromium,
    live,
    new_page,
    open_lab,
    press_until,
    wait_until,
)
from playwright.sync_api import Page  # noqa: E402

from app.ui.plots import CONTROL_WIDTH  # noqa: E402
from app.ui.scene import ARROW_SIZES, LABEL_FONT, PROJECTOR_FACTOR  # noqa: E402
from sim.study.style import PROJECTOR_FONT, PROJECTOR_WIDTH, STYLES  # noqa: E402
from tests.serving import TEACHER_HEADERS  # noqa: E402

#: The lab as students see it (tests/browser/conftest.py): shadows and the sky's light.
GRAPHICS = "full"


#: The camera's distance from the tool frame R_n in the page [m] (three.js world; the distance
#: does not depend on viser's z-up to y-up turn).
CAMERA_TO_TOOL = """() => {
  const m = window.__viserMutable, o = m?.nodeRefFromName?.['/tool/R_n'];
  if (!o || !m.camera) return null;
  const a = o.getWorldPosition(o.position.clone());
  return a.distanceTo(m.camera.getWorldPosition(o.position.clone()));
}"""


def props(page: Page, name: str) -> dict[str, Any]:
    """The props of scene node `name` as the client holds them."""
    out: dict[str, Any] = page.evaluate(
        "(n) => window.__viserSceneTree.getState()[n]?.message?.props ?? {}", name
    )
    return out


def lambda_widths(page: Page) -> list[float]:
    """The line width of λ in every live chart shown that plots it (the charts' order changes:
    a chart whose y range changes is replaced by a new one)."""
    widths: list[float] = page.evaluate(
        "() => Object.values(window.__viserTestpoints?.uplots ?? {})"
        ".filter(p => p.chart.root.offsetParent !== null)"
        ".flatMap(p => p.chart.series.filter(s => s.label === 'λ [N]').map(s => s.width))"
    )
    return widths


def root_font_px(page: Page) -> float:
    return float(
        page.evaluate("() => parseFloat(getComputedStyle(document.documentElement).fontSize)")
    )


def tick(page: Page, label: str) -> None:
    box = page.get_by_text(label, exact=True)
    box.scroll_into_view_if_needed()
    box.click()


def shot(page: Page, name: str) -> None:
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    page.screenshot(path=ARTIFACTS / f"scene-{name}")


@pytest.mark.slow
def test_the_scene_frames_the_contact_and_a_projector_enlarges_it(server: str) -> None:
    with (
        chromium() as browser,
        httpx.Client(base_url=server, timeout=10.0, headers=TEACHER_HEADERS) as api,
    ):
        try:
            page = new_page(browser)
            open_lab(page, api, server)
            wait_until("the tool frame in the page", lambda: page.evaluate(CAMERA_TO_TOOL))
            far = float(page.evaluate(CAMERA_TO_TOOL))
            assert far > 1.0, f"the first view is not an overview: {far:.2f} m from the tool"
            for overlay in ("Contact force parts", "Orientation error"):
                tick(page, overlay)
            wait_until(
                "the overlays' lines in the labels",
                lambda: (
                    "|f_t|" in props(page, "/labels/block").get("text", "")
                    and "mrad" in props(page, "/labels/block")["text"]
                ),
            )
            label = props(page, "/labels/block")
            assert label["font_screen_scale"] == pytest.approx(LABEL_FONT)
            text = label["text"]
            lines = text.split("\n")
            assert lines[0].startswith("θ ") and lines[1].startswith("1 cm = ")  # its scale
            assert "forces: 1 cm = " in text  # the force arrows' scale
            assert len(lines) == len(set(lines)) == 6  # a row each

            # Play frames the contact, and the camera stays there while the tool moves.
            page.get_by_role("button", name="Play").click()
            wait_until(
                "the close-up", lambda: (d := page.evaluate(CAMERA_TO_TOOL)) and d < 0.8, 60.0
            )
            wait_until("the tool to move on", lambda: live(api)["t"] > 1.0, 60.0)
            stopped = ("paused", "finished", "failed")
            press_until(page, "Pause", lambda: live(api)["status"] in stopped)
            near = float(page.evaluate(CAMERA_TO_TOOL))
            assert near < 0.8, f"the close-up lost the tool: {near:.2f} m from it"
            shot(page, "closeup.png")

            page.get_by_role("button", name="Overview").click()
            wait_until("the overview", lambda: page.evaluate(CAMERA_TO_TOOL) > 1.0)
            shot(page, "overview.png")

            # Projector mode: the page's type, the plots' lines, the scene's arrows and labels.
            type_before = root_font_px(page)
            widths_before = lambda_widths(page)
            assert widths_before and widths_before == pytest.approx(
                [STYLES["lambda"].width] * len(widths_before)
            )
            tick(page, "Projector mode")
            wait_until(
                "larger labels",
                lambda: (
                    props(page, "/labels/block")["font_screen_scale"]
                    == pytest.approx(LABEL_FONT * PROJECTOR_FONT)
                ),
            )
            shaft = ARROW_SIZES["force"][0] * PROJECTOR_FACTOR
            wait_until(
                "thicker arrows",
                lambda: props(page, "/force/measured")["shaft_radius"] == pytest.approx(shaft),
            )
            wait_until(
                "thicker plot lines",
                lambda: (
                    (w := lambda_widths(page))
                    and w == pytest.approx([STYLES["lambda"].width * PROJECTOR_WIDTH] * len(w))
                ),
            )
            wait_until(
                "larger type",
                lambda: root_font_px(page) == pytest.approx(type_before * PROJECTOR_FONT),
            )
            panel = page.locator('[data-dock-region="right"]').first.bounding_box()
            assert panel is not None and panel["width"] > CONTROL_WIDTH
            shot(page, "projector-overview.png")
            page.get_by_role("button", name="Contact close-up").click()
            wait_until("the close-up", lambda: page.evaluate(CAMERA_TO_TOOL) < 0.8)
            shot(page, "projector-closeup.png")

            tick(page, "Projector mode")  # and back
            wait_until(
                "the labels' size back",
                lambda: (
                    props(page, "/labels/block")["font_screen_scale"] == pytest.approx(LABEL_FONT)
                ),
            )
            wait_until("the type back", lambda: root_font_px(page) == pytest.approx(type_before))
        except BaseException:
            ARTIFACTS.mkdir(parents=True, exist_ok=True)
            for i, pg in enumerate(browser.contexts[0].pages if browser.contexts else []):
                pg.screenshot(path=ARTIFACTS / f"scene-failure-{i}.png")
            raise
