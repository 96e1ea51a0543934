"""The e-stop, one entry for every door (POST /api/estop, the live view's E-stop): every run
process signalled first (RunManager.estop, no waiting), then every study driving
(StudyService.estop), then the log line with where it came from. Signals only: it returns at
once with what it signalled (docs/safety.md)."""

from __future__ import annotations

import logging

log = logging.getLogger("rollrace.estop")


def estop_everything(manager, studies, origin: str) -> dict[str, list[int]]:
    """{"stopped": run ids, "studies": study ids}; `studies` may be None (no study service)."""
    stopped = manager.estop(wait_s=0.0)
    halted = studies.estop() if studies is not None else []
    log.warning("E-STOP from %s: runs %s, studies %s", origin, stopped or "none", halted or "none")
    return {"stopped": stopped, "studies": halted}
