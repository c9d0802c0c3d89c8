"""Waiting on what a live part shows, as the tests of servers, sessions and workers do: poll a
condition until it holds (its value is returned) or the deadline passes. The deadline is not a
wait: a condition that holds at once returns at once; it only bounds a test that would hang."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import TypeVar

T = TypeVar("T")

#: [s] The deadline unless a test names its own: long enough for a busy machine's servers.
DEADLINE = 60.0


def wait_for(
    cond: Callable[[], T],
    timeout: float = DEADLINE,
    every: float = 0.02,
    what: str = "",
    explain: Callable[[], object] | None = None,
) -> T:
    """cond()'s first truthy value, polled every `every` s; AssertionError after `timeout` s,
    naming `what` and, if given, what `explain()` says of the state then."""
    deadline = time.monotonic() + timeout
    while True:
        value = cond()
        if value:
            return value
        if time.monotonic() > deadline:
            state = f"; state: {explain()}" if explain is not None else ""
            raise AssertionError(
                f"timed out after {timeout} s waiting for {what or 'a condition'}{state}"
            )
        time.sleep(every)
