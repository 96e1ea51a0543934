"""The API's request and response objects for tracks, raceline jobs, the operator token, health
and the e-stop (pydantic: /openapi.json names each). Runs are in schemas_runs, comparisons and
files in schemas_reports, studies in schemas_studies.

Responses keep the JSON the pages read: a model names the fields every answer has, and an open
one (`Open`) passes on what else a service adds. The routes answer with `exclude_unset`, so a
field a service leaves out stays out (no `null` appears that was not there before)."""

from __future__ import annotations

from typing import Annotated, Any

from pydantic import BaseModel, ConfigDict, Field, WithJsonSchema


class Open(BaseModel):
    """A JSON object whose other keys are passed on as they are."""

    model_config = ConfigDict(extra="allow")


def described(schema: dict[str, Any]):
    """A field taken as it comes (the domain's validator checks it, with its own message), shown
    in the schema as `schema`."""
    return Annotated[Any, WithJsonSchema(schema)]


_PAIRS = {"type": "array", "items": {"type": "array", "items": {"type": "number"}, "minItems": 2, "maxItems": 2}}
_NUMBERS = {"type": "array", "items": {"type": "number"}}


# --------------------------------------------------------------------------- tracks
class TrackIn(Open):
    """A track description: `segments` ([length_m, radius_m], radius 0: straight) with `width_m`,
    or `points` ([x_m, y_m], a closed centerline) with `width_m` or per-point `w_left_m` and
    `w_right_m`. Only the name is typed here: the rest is checked by the track validator that
    the editor and the CLI use too (controller.track), so all three refuse the same tracks with
    the same message; an unknown key is refused there."""

    name: str = Field(description="unique; a track with runs edited under its own name becomes '<name> (vN)'")
    description: described({"type": "string"}) = None
    width_m: described({"type": "number", "exclusiveMinimum": 0}) = None
    segments: described(_PAIRS) = None
    points: described(_PAIRS) = None
    w_left_m: described(_NUMBERS) = None
    w_right_m: described(_NUMBERS) = None


class TrackData(Open):
    """A stored track's description, as it was sent (less its name)."""

    description: described({"type": "string"}) = None
    width_m: described({"type": "number"}) = None
    segments: described(_PAIRS) = None
    points: described(_PAIRS) = None
    w_left_m: described(_NUMBERS) = None
    w_right_m: described(_NUMBERS) = None


class TrackOut(BaseModel):
    id: int
    name: str
    data: TrackData
    version: int = Field(description="1 for a new track, one up for each new version of it")
    parent_id: int | None = Field(description="the track this one is a new version of")
    created_at: str | None
    updated_at: str | None


class TrackSaved(TrackOut):
    new_version: bool = Field(description="the edited track has runs: this is a new track (another id)")


class TrackOutline(BaseModel):
    center: list[list[float]] = Field(description="[x_m, y_m] along the centre line (at most 1500)")
    left: list[list[float]]
    right: list[list[float]]


class TrackCheck(BaseModel):
    """Whether a track would be stored (the validator's gate), without storing it."""

    ok: bool
    problem: str | None = Field(description="the validator's message; null when ok")
    length_m: float | None = Field(description="null when the track cannot be built at all")
    outline: TrackOutline | None
    spots: list[list[float]] = Field(description="[x_m, y_m] of the places the problem names")


class TrackImported(BaseModel):
    """A track file's text as a track description, not stored."""

    name: str
    data: TrackData
    note: str = Field(description="what was made of the file (a CSV's widths: their mean)")


class RacelineOut(Open):
    """The minimum-time raceline of a track (controller.raceline): its arrays along the path and
    the solve's numbers."""

    format: str
    version: int
    s: list[float] = Field(description="arc length [m]")
    x: list[float]
    y: list[float]
    v: list[float] | None = Field(None, description="speed [m/s]")
    length_m: float
    lap_time_s: float
    solve_time_s: float | None = None
    iterations: int | None = None
    status: str | None = Field(None, description="the solver's")
    track_key: str | None = None


class JobStarted(BaseModel):
    job_id: str


class JobResult(Open):
    track_id: int
    raceline_id: int | None
    computed: bool
    lap_time_s: float
    length_m: float
    solve_time_s: float
    iterations: int
    solver_status: str


class JobOut(BaseModel):
    id: str
    kind: str
    track_id: int
    status: str = Field(description="queued, running, done or failed")
    progress: float = Field(ge=0, le=1)
    message: str | None
    error: str | None
    result: JobResult | None
    created_at: float = Field(description="Unix time [s]")
    finished_at: float | None


# --------------------------------------------------------------------------- operator, health, e-stop
class TokenInfo(BaseModel):
    source: str = Field(description="environment or printed")
    hint: str


class TokenOk(BaseModel):
    ok: bool


class DbHealth(Open):
    ok: bool
    dialect: str | None = None
    url: str | None = Field(None, description="the database URL, its password masked")
    schema_revision: str | None = Field(None, description="the migration the database is at")
    error: str | None = None


class RunsHealth(BaseModel):
    active: int
    processes: int
    writes_pending: int


class Health(BaseModel):
    status: str = Field(description="ok or degraded")
    reason: str | None
    db: DbHealth
    runs: RunsHealth


class Estopped(BaseModel):
    stopped: list[int] = Field(description="the runs signalled")
    studies: list[int] = Field(description="the studies stopped")
