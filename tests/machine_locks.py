"""Locks between test processes for what the machine has only one of.

`make test` runs the suite in several worker processes (pytest-xdist, one test file per worker
at a time). The machine's PostgreSQL is one server: the fault tests stop it (test_db_outage),
and a test of another file using it at that moment would fail for no fault of its own. The
users take a shared lock for as long as they use it, the tests that stop it an exclusive one:
an fcntl lock on a file, released when its holder ends, however it ends.

The wall clock is the other thing the workers share: two real-time tests at once (each a
robot simulator at 500 Hz, an MPC and a server or two) starve each other on two cores, and a
run that falls behind its robot fails for no fault of the controller. A real-time test holds the
real-time lock while its body runs (tests/conftest.py), so at most one runs at a time; the other
worker goes on with the rest of the suite meanwhile. Lock order: PostgreSQL's (taken by
fixtures), then the real-time one (the test's call), never the other way round.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import tempfile
from collections.abc import Iterator

_POSTGRES = os.path.join(tempfile.gettempdir(), "rollrace-tests-postgresql.lock")
_REALTIME = os.path.join(tempfile.gettempdir(), "rollrace-tests-realtime.lock")


@contextlib.contextmanager
def _locked(path: str, mode: int) -> Iterator[None]:
    with open(path, "a") as f:
        fcntl.flock(f, mode)  # blocks until the other holders are done
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def using_postgresql() -> contextlib.AbstractContextManager[None]:
    """Held while a test uses the machine's PostgreSQL (several at once)."""
    return _locked(_POSTGRES, fcntl.LOCK_SH)


def stopping_postgresql() -> contextlib.AbstractContextManager[None]:
    """Held while a test may stop the machine's PostgreSQL (nobody else uses it meanwhile)."""
    return _locked(_POSTGRES, fcntl.LOCK_EX)


def on_the_wall_clock() -> contextlib.AbstractContextManager[None]:
    """Held while a real-time test runs (one at a time)."""
    return _locked(_REALTIME, fcntl.LOCK_EX)
