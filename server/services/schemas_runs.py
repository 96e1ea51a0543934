"""The API's request and response objects for runs: start, patch, the stored run, its laps and
samples, the run limits and the delivery identified from a run (see schemas.py for the rules)."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import AliasChoices, BaseModel, ConfigDict, Field, create_model

from controller.laps import SAMPLE_METRICS
from controller.run_inputs import RUN_LIMITS
from controller.telemetry import SAMPLE_COLUMNS, WHEEL_COLUMNS
from server.db.models import RUN_STATUSES
from server.services.schemas import Open

RunStatusName = Literal[RUN_STATUSES]  # a tuple subscript is the same as listing them


class RunIn(BaseModel):
    """Types only: the ranges are the run manager's (controller.run_inputs, params), so a bad
    value gets the same message here as from the CLI."""

    model_config = ConfigDict(extra="forbid")

    track_id: int
    plant: str = "bicycle"
    roll: bool = True
    laps: int = RUN_LIMITS["laps"]["default"]
    # "vmax": the field's name before it was spelled like the parameter (deprecated).
    v_max: float | None = Field(None, validation_alias=AliasChoices("v_max", "vmax"))
    seed: int = RUN_LIMITS["seed"]["default"]
    params: dict[str, Any] | None = None
    # The low level on the joint-level plants: "model" or "policy" (params.lowlevel.kind); policy:
    # a shipped policy's name or a policy file (params.lowlevel.policy; alone it means "policy").
    lowlevel: str | None = None
    policy: str | None = None
    realtime: bool = False
    # Publish the run on ROS 2 (ROS_DOMAIN_ID of the server); None: the plant's default, on for go2w.
    ros2: bool | None = None
    # go2w: the low level on the robot (`rollrace onboard`; params dds.onboard, the policy unless
    # lowlevel says), and where the pose comes from (params dds.mocap: dds, natnet:..., ros2:...).
    onboard: bool | None = None
    mocap: str | None = Field(None, max_length=300)
    notes: str = Field("", max_length=2000)


class RunPatch(BaseModel):
    """What an operator may change after a run: its notes, its tags (the whole list: it
    replaces the run's tags). The tags' rules are the store's (server.db.run_reads)."""

    model_config = ConfigDict(extra="forbid")

    notes: str | None = Field(None, max_length=2000)
    tags: list[str] | None = None


class RunOut(Open):
    """A stored run: what was asked, the exact parameters it ran with, and how it ended."""

    id: int
    track_id: int
    track_name: str | None = None
    plant: str
    roll: bool
    laps_requested: int
    laps_completed: int
    v_max: float | None = None
    seed: int
    params: dict[str, Any] | None = None
    code_version: str | None = None
    realtime: bool | None = None
    status: RunStatusName
    error: str | None = None
    notes: str | None = None
    owner: str | None = None
    created_at: str | None = None
    started_at: str | None = None
    finished_at: str | None = None
    summary: dict[str, Any] | None = None
    study_id: int | None = None
    study_point: str | None = None
    tags: list[str] | None = None


class Stage(BaseModel):
    """Where a live run's long work is (controller.run_process.stage)."""

    name: Literal["raceline", "mpc_build", "out_lap", "lap"] = Field(
        description="raceline: planned by the server before the run starts (its first run on a track, or a new "
                    "v_max); mpc_build: the run process builds the plant and the MPC; out_lap: the untimed lap; "
                    "lap: timed lap k of n")
    fraction: float | None = Field(None, ge=0, le=1, description="share of the stage done (of the lap's distance "
                                                                  "for laps); absent where nothing measures it")
    k: int | None = Field(None, description="lap: the lap being driven (1-based)")
    n: int | None = Field(None, description="lap: the timed laps asked for")
    detail: str | None = Field(None, description="raceline: the solver's step (IPOPT iteration and lap time)")


class LiveState(BaseModel):
    phase: str
    laps_done: int
    sim_time_s: float | None = None
    stage: Stage | None = None


class RunStatus(RunOut):
    live: LiveState | None = Field(None, description="while this server drives the run")


class RunDeleted(BaseModel):
    deleted: int


class _Lap(Open):
    run_id: int
    lap: int = Field(description="0: the untimed out-lap")
    time_s: float
    created_at: str | None = None


# One list per telemetry column (None where a column has no value, e.g. a bicycle's wheel loads).
Samples = create_model("Samples", __base__=Open, __doc__="A run's telemetry, column by column, in lap and t order.",
                       **{c: (list[float | None], None) for c in ("lap", *SAMPLE_COLUMNS, *WHEEL_COLUMNS)})
LapOut = create_model("LapOut", __base__=_Lap,
                      __doc__="A lap: its time and the paper's per-lap metrics (controller.laps.SAMPLE_METRICS).",
                      **{row[0]: (float | None, None) for row in SAMPLE_METRICS})


class Limits(Open):
    """GET /api/limits: what a run may ask for (controller.run_inputs.limits, the low levels and
    shipped policies) and the run statuses."""

    laps: dict[str, Any]
    v_max: dict[str, Any]
    seed: dict[str, Any]
    safety: dict[str, dict[str, Any]]
    params: Any
    lowlevel: dict[str, Any]
    policies: list[str]
    run_statuses: list[str]


class Gain(Open):
    """One input's identified delivery: gain and delay of delivered vs commanded."""

    gain: float | None
    delay_s: float | None
    rmse: float | None
    n: int
    gain_ci: list[float | None] | None = None
    delay_ci_s: list[float | None] | None = None


class PaperGains(BaseModel):
    a_x: float
    m_psi: float
    m_theta: float


class Delivery(BaseModel):
    """GET /api/runs/{id}/delivery (controller.sysid.delivery on the run's own telemetry)."""

    run_id: int
    inputs: dict[str, Gain] | None = Field(description="per input (a_x, m_psi, m_theta); None: too few samples")
    paper: PaperGains
    note: str | None
