"""A stored run's delivered command, identified from its own telemetry (GET /api/runs/{id}/delivery,
as `rollrace identify` does from a run file): per input gain, delay and their 95 % bootstrap
intervals (controller.sysid.delivery), beside the paper's gains (params.delivery). Heavy: it runs
in a worker process (server.services.heavy.delivery)."""

from __future__ import annotations

from typing import Any

from controller.jsonsafe import clean
from controller.params import Params, ParamsError, with_overrides
from controller.sysid.delivery import COMMAND_COLUMNS, STATE_COLUMNS, delivery_of_samples
from server.errors import NotFound

MIN_SAMPLES = 50  # fewer: nothing to identify
RESAMPLES = 100  # bootstrap draws: ~0.3 s for a 10-lap run


def run_delivery(store, run_id: int) -> dict[str, Any]:
    """{"run_id", "inputs": {input: {"gain", "delay_s", "rmse", "n", "gain_ci", "delay_ci_s",
    "explained", "identifiable", "why_not"}} or None, "paper": the paper's gains, "note": why there
    are no inputs, or None}. why_not: the rule of controller.sysid.delivery.why_not_identifiable
    (the plant does not deliver the input, too little excitation, too wide an interval)."""
    run = store.get_run(run_id)
    if run is None:
        raise NotFound(f"no run {run_id}")
    samples = store.get_samples(run_id, columns=["t", *STATE_COLUMNS, *COMMAND_COLUMNS])
    try:
        params = with_overrides(Params(), run.get("params") or {})
    except ParamsError:
        params = Params()  # a run stored by an older version: the MPC model's defaults
    d = params.delivery
    paper = {"a_x": d.a_x, "m_psi": d.m_psi, "m_theta": d.m_theta}
    if len(samples.get("t") or []) < MIN_SAMPLES:
        return {"run_id": run_id, "inputs": None, "paper": paper, "note": "too few samples to identify anything"}
    # a missing value (None, e.g. before the first command) as NumPy's NaN
    got = delivery_of_samples({k: [float("nan") if x is None else x for x in v] for k, v in samples.items()},
                              params, resamples=RESAMPLES, plant=run.get("plant"))
    return clean({"run_id": run_id, "inputs": got, "paper": paper, "note": None})
