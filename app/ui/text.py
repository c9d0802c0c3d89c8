"""Text from a run, a bundle, a lesson file or a user, made inert before it reaches viser's
Markdown (which renders raw HTML) or an HTML page.

`md_text(s)` shows `s` literally in Markdown: every ASCII punctuation character is
backslash-escaped (CommonMark allows it for all of them), `&`, `<` and `>` become entities, line
breaks become spaces, and the text is cut at `limit` characters. No tag, link, image or emphasis
survives. `md_body(s)` is for a lesson's own Markdown (emphasis, lists and formulas are kept):
only raw HTML is neutralised (`<` as an entity: no tag can start), so no tag or script can come
from a file; `>` stays (block quotes), `&` stays (an entity shows one character).
"""

from __future__ import annotations

import html
import string

_PUNCT = set(string.punctuation) - {"&", "<", ">"}
_ENTITIES = {"&": "&amp;", "<": "&lt;", ">": "&gt;"}


def md_text(value: object, limit: int = 200) -> str:
    """`value` as text shown literally in Markdown (see the module docstring)."""
    text = str(value).encode("utf-8", "replace").decode("utf-8")
    text = " ".join(text.split()) if any(c in text for c in "\r\n\t\v\f") else text
    if len(text) > limit:
        text = text[:limit] + "…"
    out = []
    for c in text:
        if c in _ENTITIES:
            out.append(_ENTITIES[c])
        elif c in _PUNCT:
            out.append("\\" + c)
        elif not c.isprintable():
            out.append("\ufffd")
        else:
            out.append(c)
    return "".join(out)


def plain_text(value: object, limit: int = 200) -> str:
    """`value` for a uPlot legend label (which the legend may set as HTML): one line, at most
    `limit` characters, `&`, `<` and `>` as entities (no tag can start), unprintable
    characters replaced."""
    text = " ".join(str(value).encode("utf-8", "replace").decode("utf-8").split())
    if len(text) > limit:
        text = text[:limit] + "…"
    text = "".join(c if c.isprintable() else "\ufffd" for c in text)
    return html.escape(text, quote=False)


def md_body(value: str) -> str:
    """A lesson's Markdown with raw HTML neutralised (tags shown as text, never rendered)."""
    return value.replace("<", "&lt;")


def md_lines(value: object, max_lines: int = 40, limit: int = 300) -> str:
    """Lines of text (a traceback) shown literally in Markdown: each line as md_text does it,
    its indentation kept (as no-break spaces), joined by hard line breaks; the last max_lines
    lines, each cut at `limit` characters."""
    lines = str(value).splitlines()[-max_lines:]
    out = []
    for line in lines:
        body = line.lstrip(" ")
        out.append("\u00a0" * (len(line) - len(body)) + md_text(body, limit))
    return "  \n".join(out)


__all__ = ["md_body", "md_lines", "md_text", "plain_text"]
