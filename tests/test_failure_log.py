"""server.errors.FailureLog: a loop's repeating failure is logged once per change of state,
with the count (a PostgreSQL outage once wrote the live scene's traceback 20 times a second)."""

from __future__ import annotations

import logging

from server.errors import FailureLog, Unavailable

log = logging.getLogger("rollrace.test.failure_log")


def test_one_line_per_change_of_state_with_the_count(caplog):
    caplog.set_level(logging.WARNING, logger=log.name)
    f = FailureLog(log, "live scene update")
    f.ok()  # nothing failed: nothing to say
    for _ in range(920):
        f.failed(Unavailable("database unavailable: connection refused"))
    assert [r.getMessage() for r in caplog.records] == [
        "live scene update failed: Unavailable: database unavailable: connection refused"]
    assert caplog.records[0].exc_info is None  # the database away is no bug: no traceback
    f.ok()
    f.ok()
    assert caplog.records[-1].getMessage() == ("live scene update recovered after 920 failures in a row "
                                               "(Unavailable: database unavailable: connection refused)")
    assert len(caplog.records) == 2


def test_a_bug_gets_its_traceback_once_and_another_failure_closes_the_first(caplog):
    caplog.set_level(logging.WARNING, logger=log.name)
    f = FailureLog(log, "housekeeping")
    for _ in range(3):
        try:
            {}["x"]
        except KeyError as exc:
            f.failed(exc)
    f.failed(Unavailable("database unavailable"))
    msgs = [r.getMessage() for r in caplog.records]
    assert msgs == ["housekeeping failed: KeyError: 'x'",
                    "housekeeping then failed otherwise after 3 failures in a row (KeyError: 'x')",
                    "housekeeping failed: Unavailable: database unavailable"]
    assert caplog.records[0].exc_info is not None and caplog.records[0].levelno == logging.ERROR
    assert f.current == "Unavailable: database unavailable" and f.count == 1
