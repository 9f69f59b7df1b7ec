"""Service settings: environment (``TRAILERPLAN_*``) and ``trailerplan serve`` flags."""

from __future__ import annotations

import os
from pathlib import Path

from pydantic import Field, field_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

from trailerplan.fleet.admission import Admission
from trailerplan.planner.problem import MAX_TIME_LIMIT

__all__ = ["DEFAULT_PLAN_RETENTION", "Settings"]

# Plans kept unless told otherwise: a plan is about 200 kB in the database (measured: 77.5 MB
# in 60 s of load, 390 plans), so the store stays near 2 GB instead of growing without end.
DEFAULT_PLAN_RETENTION = 10_000


class Settings(BaseSettings):
    """Everything the service can be told; nothing is built until ``create_app`` runs."""

    model_config = SettingsConfigDict(env_prefix="TRAILERPLAN_", extra="ignore")

    host: str = "127.0.0.1"
    port: int = Field(8000, ge=1, le=65535)
    data_dir: Path = Path("data")
    database_url: str = Field("", description="sqlite:///PATH; default: sqlite under data_dir")
    workers: int = Field(default_factory=lambda: max(1, os.cpu_count() or 1), ge=1, le=64)
    queue_size: int = Field(
        16, ge=1, le=100_000, description="plans, jobs and batch missions waiting or running before 503"
    )
    max_body_bytes: int = Field(20_000_000, ge=1024)
    max_map_cells: int = Field(40_000_000, ge=100, le=1_000_000_000)
    max_map_features: int = Field(5_000, ge=1, le=100_000)
    max_map_vertices: int = Field(100_000, ge=4, le=10_000_000)
    default_time_limit: float = Field(5.0, gt=0, le=MAX_TIME_LIMIT)
    max_time_limit: float = Field(60.0, gt=0, le=MAX_TIME_LIMIT)
    api_key: str | None = Field(None, description="when set, every route but /health wants X-API-Key")
    worker_memory_mb: int | None = Field(
        4096,
        ge=768,  # below this a worker cannot even import its libraries
        le=1_048_576,
        description="address-space cap of each planning worker (MiB); 0 or unset: none",
    )
    max_trailers: int = Field(16, ge=0, le=64, description="trailers a train may have")
    docs_require_key: bool = Field(
        False, description="with an API key: /openapi.json wants it too, and /docs and /redoc are off"
    )
    plan_retention: int | None = Field(
        DEFAULT_PLAN_RETENTION,
        ge=1,
        le=10_000_000,
        description="keep only this many newest plans (0: keep all, and the store grows without bound)",
    )
    min_free_mb: int = Field(
        16,
        ge=0,
        le=1_048_576,
        description="under this much free space in the data dir (MiB) writes answer 507 (/health: degraded)",
    )

    idempotency_ttl_s: float = Field(
        86_400.0, gt=0, le=30 * 86_400, description="how long an Idempotency-Key is remembered (s)"
    )
    max_jobs: int = Field(1000, ge=1, le=1_000_000, description="async jobs kept; the oldest finished go")
    max_batch_missions: int = Field(500, ge=1, le=100_000, description="missions one POST /batches may hold")
    max_running_batches: int = Field(4, ge=1, le=1000, description="batches planning at once before 503")
    cluster: str | None = Field(
        None, description="tcp://HOST:PORT of a Dask scheduler that plans instead of the local pool"
    )
    mqtt_url: str | None = Field(
        None, description="mqtt://[USER:PASSWORD@]HOST[:PORT] of the broker that carries VDA 5050 orders"
    )
    mqtt_interface: str = Field("uagv", min_length=1, max_length=100, description="VDA 5050 interfaceName")

    @field_validator("api_key")
    @classmethod
    def _key_not_empty(cls, v: str | None) -> str | None:
        # An empty key would let an empty header in: refuse it at start-up.
        if v is not None and not v.strip():
            raise ValueError("TRAILERPLAN_API_KEY is set but empty; unset it or give a key")
        return v

    @field_validator("worker_memory_mb", "plan_retention", mode="before")
    @classmethod
    def _zero_is_none(cls, v: object) -> object:
        return None if v in (0, "0", "") else v

    def admission(self) -> Admission:
        """The limits every plan, job and batch mission is admitted under: one place for all three."""
        return Admission(
            max_time_limit=self.max_time_limit,
            default_time_limit=self.default_time_limit,
            max_trailers=self.max_trailers,
            max_missions=self.max_batch_missions,
        )

    def sqlite_path(self) -> Path:
        """The SQLite file the database URL names."""
        url = self.database_url or f"sqlite:///{self.data_dir / 'trailerplan.db'}"
        if not url.startswith("sqlite:///"):
            raise ValueError(f"only sqlite:/// database URLs are supported, got {url!r}")
        return Path(url[len("sqlite:///") :])
