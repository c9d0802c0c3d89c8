"""Formulas typeset as mathematics in the lab's Markdown: `$...$` inline, `$$...$$` on a line.

A lesson writes σ = ∫(K_β s₁ + sign(s₁)) dt of eq. (31) as
`$\\sigma = \\int (K_\\beta s_1 + \\mathrm{sign}(s_1))\\,dt$`; `typeset` replaces it with an image
of the formula that matplotlib's mathtext draws (a TeX subset, no LaTeX installation needed) as
SVG, embedded as a data URL painted in a box sized in em (viser's Markdown renders raw HTML; its
own image syntax would stretch the formula to the panel's width), so a formula never wraps in
the middle and reads as in the paper.

The source comes from a file (a teacher's lessons folder): it only ever becomes the paths of an
SVG that matplotlib writes (glyphs as paths, no text, no script) and the box's aria-label,
which is escaped (html.escape); the text around it goes through app.ui.text.md_body. A
formula that mathtext cannot parse is shown as its source, escaped. The cost is bounded:
formulas longer than MAX_FORMULA characters and those past MAX_FORMULAS in one text are left as
source, and each distinct formula is drawn once (cached).
"""

from __future__ import annotations

import base64
import functools
import html
import io
import re
import threading

from app.ui.text import md_body, md_text

#: Characters of one formula's source at most (a longer one is shown as its source).
MAX_FORMULA = 300
#: Formulas typeset in one text at most (the rest are shown as their source).
MAX_FORMULAS = 60
#: Point sizes of an inline formula and of a displayed one ($$...$$).
INLINE_PT, DISPLAY_PT = 11.0, 13.0
#: How much larger than the text a formula is drawn (mathtext's Computer Modern against the
#: panel's sans serif: about the same x-height). A formula wider than the panel is shrunk
#: whole (background-size: contain), never stretched.
GLYPH_SCALE = 1.4
#: The panel's text colour (viser's light theme).
INK = "#1f2430"

# $$...$$ first (a display formula), then $...$ not touching a space inside its dollars (so
# "costs $5 and $6" is not a formula) and not an escaped \$.
_FORMULA = re.compile(
    r"\$\$(?P<display>[^$]+?)\$\$|(?<![\\$\w])\$(?P<inline>[^\s$](?:[^$\n]*?[^\s$\\])?)\$(?![\w$])"
)
_LOCK = threading.Lock()  # matplotlib's mathtext keeps global state: one drawing at a time


@functools.lru_cache(maxsize=1024)
def formula_svg(tex: str, size: float = INLINE_PT) -> str | None:
    """The SVG of `$tex$` drawn by mathtext, or None if mathtext cannot parse it."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    from matplotlib import mathtext, rc_context
    from matplotlib.font_manager import FontProperties

    buf = io.BytesIO()
    with _LOCK, rc_context({"svg.fonttype": "path", "mathtext.fontset": "cm"}):
        try:
            mathtext.math_to_image(
                f"${tex}$", buf, prop=FontProperties(size=size), format="svg", color=INK
            )
        except ValueError:  # a parse error names the position in the formula
            return None
    return _compact(buf.getvalue().decode("utf-8"))


def _compact(svg: str) -> str:
    """The SVG without its metadata, comments and white background, numbers to 0.01."""
    svg = re.sub(r"<metadata>.*?</metadata>|<!--.*?-->", "", svg, flags=re.S)
    svg = re.sub(r'<g id="patch_1">.*?</g>', "", svg, count=1, flags=re.S)  # no background
    svg = re.sub(r"(\d+\.\d\d)\d+", r"\1", svg)
    return re.sub(r"\s+", " ", svg)


def formula_image(tex: str, display: bool = False) -> str:
    """One formula as the panel shows it: a box of its size in em (an inline one sits on the
    line, a displayed one on a line of its own) painted with its SVG, or its escaped source if
    it cannot be drawn. A box, not an <img>: viser turns an image into a Mantine Image capped at
    15 rem wide, which shrank a displayed formula to an unreadable size."""
    size = DISPLAY_PT if display else INLINE_PT
    svg = formula_svg(tex, size) if len(tex) <= MAX_FORMULA else None
    if svg is None:
        return md_text(tex, MAX_FORMULA)
    box = re.search(r'<svg[^>]*\bwidth="([0-9.]+)pt" height="([0-9.]+)pt"', svg)
    # 1 em is the panel's text; Computer Modern reads smaller than its sans serif at one size
    w, h = (GLYPH_SCALE * float(v) / INLINE_PT for v in box.groups()) if box else (8.0, 1.5)
    data = base64.b64encode(svg.encode("utf-8")).decode("ascii")
    layout = "display:block;margin:0.4em auto" if display else "display:inline-block"
    return (
        f'<span class="formula" role="img" aria-label="{html.escape(tex[:MAX_FORMULA])}" '
        f'style="{layout};width:{w:.2f}em;height:{h:.2f}em;max-width:100%;vertical-align:middle;'
        f'background:url(data:image/svg+xml;base64,{data}) center/contain no-repeat"></span>'
    )


def typeset(markdown: str) -> str:
    """`markdown` with each `$...$` and `$$...$$` replaced by its formula's image. The text
    around the formulas is left as it is: pass it through md_body first (lesson_markdown)."""
    count = 0

    def one(match: re.Match[str]) -> str:
        nonlocal count
        count += 1
        if count > MAX_FORMULAS:
            return md_text(html.unescape(match.group(0)), MAX_FORMULA + 4)
        display = match.group("display")
        if display is not None:
            return formula_image(html.unescape(display.strip()), display=True)
        return formula_image(html.unescape(match.group("inline")))

    return _FORMULA.sub(one, markdown)


def lesson_markdown(text: str) -> str:
    """A lesson's Markdown as the lab shows it: raw HTML neutralised (md_body), then the
    formulas typeset (their source read back from md_body's entities; the only tags are the
    images this module writes)."""
    return typeset(md_body(text))


__all__ = [
    "MAX_FORMULA",
    "MAX_FORMULAS",
    "formula_image",
    "formula_svg",
    "lesson_markdown",
    "typeset",
]
