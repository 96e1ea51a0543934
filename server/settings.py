"""The server's settings: one pydantic-settings class, read from the environment (and `.env`).

`DATABASE_URL` keeps its conventional name (no prefix); everything else is `ROLLRACE_*`:

    DATABASE_URL=postgresql+psycopg://user:pw@host/db   # default sqlite:///data/rollrace.db
    ROLLRACE_OPERATOR_TOKEN=...      ROLLRACE_PORT=8000          ROLLRACE_HOST=127.0.0.1
    ROLLRACE_MAX_CONCURRENT_RUNS=2   ROLLRACE_CORS_ORIGINS=http://a,http://b   (or a JSON list)
    ROLLRACE_DATA_DIR=data           ROLLRACE_VISER_PORT=8081
    ROLLRACE_MAX_QUEUED_RUNS=8       ROLLRACE_HEARTBEAT_S=5      ROLLRACE_HEARTBEAT_TIMEOUT_S=30
    ROLLRACE_READ_CACHE_MAX_AGE_S=2  (0: every read queries the database)
    ROLLRACE_EXECUTOR=local          (local: a process per run; thread: on a thread of the server)
                                     (ray: an actor per run; ROLLRACE_RAY_ADDRESS, else RAY_ADDRESS, else local)
    ROLLRACE_STUDY_EXECUTOR=ray      (POST /api/studies: ray, pool, sequential, or off)
    ROLLRACE_ESTOP_REQUIRES_TOKEN=0  (1: POST /api/estop needs the operator token; see docs/safety.md)
    ROLLRACE_DEADMAN_S=5             (a wall-clock run whose supervisor is silent this long stops itself; 0: off)
    ROLLRACE_HEAVY_WORKERS=2         ROLLRACE_HEAVY_QUEUE=6  (reports, comparisons, deliveries, Parquet: worker processes)

Use `get_settings()` (cached; `get_settings.cache_clear()` after changing the environment,
e.g. in tests) or build `Settings(...)` directly and inject it. A service built without settings
uses `Settings.defaults()`, which reads neither the environment nor `.env`.
"""

from __future__ import annotations

import json
from functools import lru_cache
from typing import Annotated, Any, Literal

from pydantic import AliasChoices, Field, field_validator
from pydantic_settings import BaseSettings, NoDecode, SettingsConfigDict


class Settings(BaseSettings):
    model_config = SettingsConfigDict(
        env_prefix="ROLLRACE_",
        env_file=".env",
        env_file_encoding="utf-8",
        extra="ignore",
        populate_by_name=True,
    )

    # Any SQLAlchemy URL; a bare postgresql:// URL is run on psycopg 3 (see server.db.engine).
    database_url: str = Field(
        default="sqlite:///data/rollrace.db",
        validation_alias=AliasChoices("DATABASE_URL", "ROLLRACE_DATABASE_URL"),
    )
    host: str = "127.0.0.1"
    port: int = Field(default=8000, ge=1, le=65535)
    # Control endpoints (start, stop, e-stop) need it; None: the server makes one at start and
    # prints it once to stderr (server.app), so control is never open without a token.
    operator_token: str | None = Field(default=None, repr=False)  # never printed or logged
    max_concurrent_runs: int = Field(default=2, ge=1)
    # Runs waiting for a worker; past it POST /api/runs answers 429.
    max_queued_runs: int = Field(default=8, ge=0)
    # Owners stamp their active runs this often; a run whose stamp is older than the time-out
    # (and whose owner is not a live local process) is stale to a starting server.
    heartbeat_s: float = Field(default=5.0, gt=0)
    heartbeat_timeout_s: float = Field(default=30.0, gt=0)
    # Closed by default: the dashboard is served by the same origin.
    cors_origins: Annotated[list[str], NoDecode] = []
    data_dir: str = "data"
    # The hot reads' JSON (runs list, laps, samples) is served from memory until the store
    # writes (server.api.read_cache); this bounds how stale another server's writes can leave
    # it [s]. 0: no cache (every read queries the database).
    read_cache_max_age_s: float = Field(default=2.0, ge=0)
    viser_port: int = Field(default=8081, ge=1, le=65535)
    # How a wall-clock run's process is scheduled (controller.run_process.run.raise_priority):
    # "realtime" asks for SCHED_FIFO (falls back to a higher nice, then to normal, without
    # privileges), so the robot's loop runs ahead of HTTP, the 3D view and any load on the host.
    run_priority: Literal["realtime", "normal"] = "realtime"
    # Where runs execute (server.services.executor): "local", each in its own process (the
    # default), or "thread", on a thread of the server's process (the old in-process design:
    # shares the server's GIL; for debugging and the `rollrace bench control` baseline), or
    # "ray", each as a Ray actor with one CPU (server.services.executor_ray; needs ray installed).
    executor: Literal["local", "thread", "ray"] = "local"
    # The Ray cluster of `executor = "ray"` ("HEAD:6379"); None: Ray's RAY_ADDRESS, else a local Ray.
    ray_address: str | None = None
    # How a study started with POST /api/studies runs its points (rollrace.study's executors,
    # in a driver process of its own): "ray" (RAY_ADDRESS names a cluster, else a local Ray),
    # "pool" or "sequential" without Ray; "off": the server starts no studies (503).
    study_executor: Literal["ray", "pool", "sequential", "off"] = "ray"
    # The e-stop is open by default: stopping is always safe, and whoever sees the robot must be
    # able to stop it from a fresh browser. True: it needs the operator token like every write.
    estop_requires_token: bool = False
    # The dead-man of each wall-clock run [s]: a run whose supervisor has not read from it for
    # this long brings the robot to the soft stop by itself (docs/safety.md). 0: off.
    deadman_s: float = Field(default=5.0, ge=0)
    # Reports, comparisons, deliveries, lap comparisons and study Parquet files run in this many
    # worker processes (server.services.heavy);
    # past `heavy_queue` more waiting, such a request answers 429 with Retry-After.
    heavy_workers: int = Field(default=2, ge=1, le=64)
    heavy_queue: int = Field(default=6, ge=0, le=1000)
    # After SIGTERM (and uvicorn's 2 s grace for requests in flight): how long study drivers and
    # run processes get to end before they are killed [s]. 7: the server is gone within 10 s.
    shutdown_s: float = Field(default=7.0, gt=0, le=120)

    @classmethod
    def defaults(cls) -> Settings:
        """The declared defaults alone, read from neither the environment nor `.env`: what a
        service constructed without settings runs with, the same on every machine."""
        return cls.model_construct()

    @field_validator("executor", "study_executor", mode="before")
    @classmethod
    def _executor_name(cls, value: Any) -> Any:
        return value.strip().lower() if isinstance(value, str) else value

    @field_validator("cors_origins", mode="before")
    @classmethod
    def _split_origins(cls, value: Any) -> Any:
        """Accept a JSON list or a comma-separated string from the environment."""
        if isinstance(value, str):
            text = value.strip()
            if text.startswith("["):
                return json.loads(text)
            return [part.strip() for part in text.split(",") if part.strip()]
        return value

    @field_validator("operator_token", mode="before")
    @classmethod
    def _empty_token_is_none(cls, value: Any) -> Any:
        return None if isinstance(value, str) and not value.strip() else value


@lru_cache
def get_settings() -> Settings:
    """The process's settings (cached); call `get_settings.cache_clear()` to re-read them."""
    return Settings()
