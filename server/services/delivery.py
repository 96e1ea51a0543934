"""A stored run's delivered command, identified from its own telemetry (GET /api/runs/{id}/delivery,
as `rollrace identify` does from a run file): per input gain, delay and their 95 % bootstrap
intervals (controller.sysid.delivery), beside the paper's gains (params.delivery). Heavy: it runs
in a worker process (server.services.heavy.delivery)."""

from __future__ import annotations

from typing import Any

from controller.jsonsafe import clean
from controller.params import Params, ParamsError, with_overrides
from controller.sysid.delivery import COMMAND_COLUMNS, STATE_COLUMNS, run_delivery as delivery_of_run
from server.errors import NotFound


def run_delivery(store, run_id: int) -> dict[str, Any]:
    """{"run_id", "inputs": {input: {"gain", "delay_s", "rmse", "n", "gain_ci", "delay_ci_s",
    "explained", "identifiable", "why_not"}} or None, "paper": the paper's gains, "note": why there
    are no inputs, or None} (controller.sysid.delivery.run_delivery). why_not: the rule of
    controller.sysid.delivery.why_not_identifiable (the plant does not deliver the input, too
    little excitation, too wide an interval)."""
    run = store.get_run(run_id)
    if run is None:
        raise NotFound(f"no run {run_id}")
    samples = store.get_samples(run_id, columns=["t", *STATE_COLUMNS, *COMMAND_COLUMNS])
    try:
        params = with_overrides(Params(), run.get("params") or {})
    except ParamsError:
        params = Params()  # a run stored by an older version: the MPC model's defaults
    return clean({"run_id": run_id, **delivery_of_run(samples, params, run.get("plant"))})
