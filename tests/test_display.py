"""app.lab.display: one thread gives every session's publisher its turns."""

from __future__ import annotations

import threading
import time

from app.lab.display import Display
from tests.waiting import wait_for


class Source:
    """A frame source that counts its turns (and may raise, or block in one)."""

    def __init__(self, name: str, period: float = 0.01, fail: bool = False) -> None:
        self.name, self.period, self.fail = name, period, fail
        self.turns = 0
        self.block: threading.Event | None = None
        self.inside = threading.Event()

    def turn(self, now: float) -> float:
        self.turns += 1
        if self.block is not None:
            self.inside.set()
            self.block.wait(10.0)
        if self.fail:
            raise RuntimeError("a client that refuses messages")
        return now + self.period


def test_one_thread_turns_every_source_and_a_failing_one_does_not_stop_the_others() -> None:
    display = Display()
    sources = [Source(f"s{i}", fail=i == 0) for i in range(12)]
    for s in sources:
        display.add(s)
    wait_for(lambda: all(s.turns >= 3 for s in sources))
    names = [t.name for t in threading.enumerate()]
    assert names.count("forcelab-display") >= 1
    assert len(display) == 12
    for s in sources:
        display.remove(s)
    assert len(display) == 0


def test_remove_waits_for_a_turn_under_way_and_no_turn_follows() -> None:
    display = Display()
    slow = Source("slow")
    slow.block = threading.Event()
    display.add(slow)
    assert slow.inside.wait(10.0)
    removed = threading.Event()
    remover = threading.Thread(target=lambda: (display.remove(slow), removed.set()))
    remover.start()
    time.sleep(0.05)
    assert not removed.is_set(), "remove returned while the source was still showing"
    slow.block.set()
    remover.join(10.0)
    assert removed.is_set()
    turns = slow.turns
    time.sleep(0.05)
    assert slow.turns == turns, "a removed source got another turn"
