"""Small helpers the tests share (imported as `support`; pytest puts tests/ on the path)."""

from __future__ import annotations

import time


def wait_until(predicate, timeout: float = 30.0, what: str = "condition", step: float = 0.005) -> float:
    """Poll `predicate` until true; the seconds it took (AssertionError after `timeout`). The
    time-outs only bound a hang: speeds are measured by `rollrace bench`, never here."""
    t0 = time.perf_counter()
    while not predicate():
        if time.perf_counter() - t0 > timeout:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        time.sleep(step)
    return time.perf_counter() - t0
