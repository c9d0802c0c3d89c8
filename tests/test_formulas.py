"""Formulas in a lesson's Markdown typeset as images (app.ui.formulas): what is a formula, what
is not, what a broken or hostile one becomes, and the bounds on the work."""

from __future__ import annotations

import base64
import re

from app.lessons.lesson import LESSONS_DIR, load_lesson
from app.ui.formulas import MAX_FORMULA, MAX_FORMULAS, formula_svg, lesson_markdown, typeset

IMAGE = re.compile(
    r'<span class="formula" role="img" aria-label="(?P<alt>[^"<>]*)" style="display:[a-z-]+;'
    r"(?:margin:[^;]*;)?width:(?P<w>[0-9.]+)em;height:(?P<em>[0-9.]+)em;[^\"<>]*"
    r'url\(data:image/svg\+xml;base64,(?P<data>[A-Za-z0-9+/=]+)\)[^"<>]*"></span>'
)


def _svgs(markdown: str) -> list[str]:
    return [base64.b64decode(m.group("data")).decode() for m in IMAGE.finditer(markdown)]


def test_a_formula_becomes_an_svg_of_paths_as_high_as_the_text() -> None:
    out = typeset(r"eq. (31): $\sigma = \int (K_\beta s_1 + \mathrm{sign}(s_1))\,dt$.")
    (svg,) = _svgs(out)
    assert out.startswith('eq. (31): <span class="formula"') and out.endswith("</span>.")
    assert svg.lstrip().startswith("<?xml") and "<path" in svg
    assert "<text" not in svg and "<script" not in svg  # glyphs as paths, nothing else
    assert "#ffffff" not in svg  # no white box behind it (the panel's own background shows)
    em = float(next(IMAGE.finditer(out)).group("em"))
    assert 1.0 < em < 3.5  # an integral sign higher than a line, not the panel's width
    assert "display:inline-block" in out


def test_dollars_that_are_not_formulas_stay_text() -> None:
    for text in ("it costs $5 and $6", r"an escaped \$x$ stays", "one $ alone", "$ spaced $"):
        assert typeset(text) == text


def test_a_display_formula_sits_on_its_own_line() -> None:
    out = typeset(r"before $$\dot x_a = {}^0\dot p_d$$ after")
    assert len(_svgs(out)) == 1 and "display:block" in out


def test_a_broken_or_hostile_formula_is_shown_as_its_escaped_source() -> None:
    assert formula_svg(r"\frac{") is None
    out = typeset(r"bad $\frac{$ end")
    assert not _svgs(out) and r"\\frac\{" in out
    hostile = lesson_markdown(
        r'<b>x</b> $a<b" onerror="alert(1)$ and $x](javascript:alert(1))$ <script>'
    )
    tags = re.findall(r"<[a-z]+", hostile)
    assert set(tags) <= {"<span"}  # the only tags are the formulas' boxes
    assert "onerror=" not in IMAGE.sub("", hostile).replace("&lt;", "")  # as text only
    for m in IMAGE.finditer(hostile):
        assert '"' not in m.group("alt")  # the source cannot leave its attribute


def test_the_work_is_bounded() -> None:
    long = "$" + "x+" * MAX_FORMULA + "x$"
    assert not _svgs(typeset(long))  # too long: its source, escaped
    many = " ".join(f"$x_{{{i}}}$" for i in range(MAX_FORMULAS + 5))
    assert len(_svgs(typeset(many))) == MAX_FORMULAS


def test_lesson_6_writes_its_equations_as_formulas_that_all_typeset() -> None:
    lesson = load_lesson(LESSONS_DIR / "06-quaternion.md")
    shown = lesson_markdown(lesson.body)
    assert len(_svgs(shown)) >= 5 and "$" not in IMAGE.sub("", shown)
