"""The API's request and response objects for studies (see schemas.py for the rules).

POST /api/studies reads its body raw (a JSON object or the TOML of `rollrace study`), so the
spec's model is what /openapi.json shows for it (server.app adds it to the components); the
spec's checks are the study's own (controller.study.spec), with their messages."""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel, Field

from server.services.schemas import Open


class StudySpec(Open):
    """A study spec (as `rollrace study`'s TOML): its points are every combination of the axes'
    values, plants, roll ON/OFF and seeds."""

    name: str
    track: int | str = Field(description="a stored track's id or name, or a file under tracks/")
    plants: list[str] | None = None
    roll: list[str | bool] | None = None
    laps: int | None = None
    seeds: list[int] | None = None
    axes: dict[str, list[Any]] | None = Field(None, description="dotted parameter -> its values")


class StudyProgress(BaseModel):
    total: int
    done: int
    failed: int
    remaining: int
    by_status: dict[str, int]


class StudyDriver(Open):
    """The study's driver as this server knows it (None: not started here)."""

    mode: str = Field(description="thread or process")
    executor: str
    alive: bool
    exit_code: int | None = None
    error: str | None = None


class StudySummary(Open):
    id: int
    name: str
    spec: dict[str, Any] | None = None
    n_points: int
    status: str = Field(description="running, completed, incomplete or stopped")
    reason: str | None = None
    runs: int
    created_at: str | None = None
    updated_at: str | None = None
    axes: list[str]
    progress: StudyProgress
    driver: StudyDriver | None


class StudyOut(StudySummary):
    metrics: list[str]
    rows: list[dict[str, Any]] | None = Field(None, description="one per run: axes' values, roll, plant, seed, "
                                                                 "status, metrics, run_id (left out with ?rows=false)")
    points: int | None = Field(None, description="POST: how many points the spec has")


class StudyPage(BaseModel):
    items: list[StudySummary]
    total: int
    limit: int
    offset: int
