"""Locks between test processes for what the machine has only one of.

`make test` runs the suite in several worker processes (pytest-xdist, one test file per worker
at a time). The machine's PostgreSQL is one server: the fault tests stop it (test_db_outage),
and a test of another file using it at that moment would fail for no fault of its own. The
users take a shared lock for as long as they use it, the tests that stop it an exclusive one:
an fcntl lock on a file, released when its holder ends, however it ends.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import tempfile
from collections.abc import Iterator

_POSTGRES = os.path.join(tempfile.gettempdir(), "rollrace-tests-postgresql.lock")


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
