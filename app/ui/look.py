"""How a page of the lab opens: projector mode and the graphics (no viser here: the command
line reads it before anything heavy is imported)."""

from __future__ import annotations

from dataclasses import dataclass

#: The graphics a page may draw with (PageLook.graphics).
GRAPHICS = ("full", "fast")


@dataclass(frozen=True)
class PageLook:
    """How every page of a lab opens (`forcelab serve --projector --graphics fast`); each page's
    View folder changes it for that page."""

    #: Projector mode: large type, thick lines, arrows and labels.
    projector: bool = False
    #: "full" (shadows, the sky's light on the metal) or "fast" (neither): a computer without a
    #: graphics card draws the scene on its CPU (a software renderer, as Chromium's SwiftShader
    #: in CI), and drew a playing run at 2.3 frames/s with them and 6 without (1366 x 768).
    graphics: str = "full"


#: How a page opens unless `forcelab serve` is told otherwise.
DEFAULT_LOOK = PageLook()
