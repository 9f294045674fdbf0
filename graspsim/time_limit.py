"""A policy's call under a time limit, on one torch thread: a hung prediction becomes PolicyTimeout, whether
the call runs at load (policy_check's probe) or in an attempt (protocol.attempt)."""

from __future__ import annotations

import contextlib
import signal
import sys
import threading
from collections.abc import Callable
from typing import Any


class PolicyTimeout(BaseException):
    """policy.predict ran past ExecutionConfig.policy_timeout_s.  A BaseException, so a policy's own
    `except Exception` cannot swallow it."""


def call_with_time_limit(fn: Callable[[Any], Any], arg: Any, limit_s: float) -> Any:
    """fn(arg), or PolicyTimeout once it has run `limit_s` seconds.

    In a main thread (the serial backend, every spawned pool worker) SIGALRM interrupts the call itself, at
    the next Python bytecode: a sleep or a Python loop stops there, a long native call (one torch kernel) at its
    end.  Elsewhere (a thread, or a main thread whose real-time timer is already armed by someone else) a
    watchdog waits for the call in a helper thread and gives up on it after the limit: the abandoned call runs
    on in the background, as no thread can be stopped from outside."""
    in_main = threading.current_thread() is threading.main_thread()
    with one_torch_thread():
        if in_main and hasattr(signal, "setitimer") and signal.getitimer(signal.ITIMER_REAL)[0] == 0.0:
            return _call_under_alarm(fn, arg, limit_s)
        return _call_under_watchdog(fn, arg, limit_s)


@contextlib.contextmanager
def one_torch_thread() -> Any:
    """Run a prediction on one torch thread, the count restored after.  A network's outputs depend in their last
    bits on torch's intra-op thread count (the order of its sums), and a last bit can move a contact force or
    flip a borderline grasp: one thread everywhere keeps an attempt's outcome the same in a serial run (torch's
    default: every core), in a pool worker, in `show`, `report` and `replay`, on any machine's core count."""
    torch = sys.modules.get("torch")  # a policy without torch never pays its import
    before = torch.get_num_threads() if torch is not None else 1
    if before != 1:
        torch.set_num_threads(1)
    try:
        yield
    finally:
        if before != 1:
            torch.set_num_threads(before)


def _call_under_alarm(fn: Callable[[Any], Any], arg: Any, limit_s: float) -> Any:
    armed = [True]  # an alarm landing after fn returned (before the timer is cleared) must not count

    def expire(signum: int, frame: Any) -> None:
        if armed[0]:
            raise PolicyTimeout(limit_s)

    previous = signal.signal(signal.SIGALRM, expire)
    signal.setitimer(signal.ITIMER_REAL, limit_s)
    try:
        result = fn(arg)
        armed[0] = False
        return result
    finally:
        armed[0] = False
        signal.setitimer(signal.ITIMER_REAL, 0.0)
        signal.signal(signal.SIGALRM, previous)


def _call_under_watchdog(fn: Callable[[Any], Any], arg: Any, limit_s: float) -> Any:
    outcome: dict[str, Any] = {}

    def call() -> None:
        try:
            outcome["value"] = fn(arg)
        except BaseException as exc:  # handed to the caller's thread below
            outcome["error"] = exc

    worker = threading.Thread(target=call, name="policy.predict", daemon=True)
    worker.start()
    worker.join(limit_s)
    if worker.is_alive():
        raise PolicyTimeout(limit_s)
    if "error" in outcome:
        raise outcome["error"]
    return outcome["value"]
