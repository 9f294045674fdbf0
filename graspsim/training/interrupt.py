"""Ctrl-C during training: the first ends the run after the current step, saved; a second stops at once.

A save in the middle of an optimiser step would resume from weights its step counter does not describe, so
the first Ctrl-C only raises a flag the loop reads between steps.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator
from typing import Any


class InterruptRequest:
    """Whether Ctrl-C asked the run to stop (`requested`), set while `listening()` holds SIGINT."""

    def __init__(self) -> None:
        self.requested = False

    @contextlib.contextmanager
    def listening(self) -> Iterator[None]:
        """SIGINT raises the flag (a second one KeyboardInterrupt) inside the block; the previous handler after.
        Off the main thread, where no handler can be installed, Ctrl-C keeps its default."""
        self.requested = False
        if threading.current_thread() is not threading.main_thread():
            yield
            return

        def handler(signum: int, frame: Any) -> None:
            if self.requested:
                raise KeyboardInterrupt
            self.requested = True

        previous = signal.signal(signal.SIGINT, handler)
        try:
            yield
        finally:
            signal.signal(signal.SIGINT, previous)


__all__ = ["InterruptRequest"]
