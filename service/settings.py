"""Service settings: environment (``TRAILERPLAN_*``) and ``trailerplan serve`` flags."""

from __future__ import annotations

import ipaddress
import os
import re
import socket
from pathlib import Path
from typing import Literal

from pydantic import Field, field_validator, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

from trailerplan.fleet.admission import Admission
from trailerplan.fleet.matrix import MAX_MATRIX_PAIRS
from trailerplan.planner.problem import MAX_TIME_LIMIT

__all__ = ["DEFAULT_PLAN_RETENTION", "Settings", "is_loopback"]

# Plans kept unless told otherwise: a plan is about 200 kB in the database (measured: 77.5 MB
# in 60 s of load, 390 plans), so the store stays near 2 GB instead of growing without end.
DEFAULT_PLAN_RETENTION = 10_000

# A VDA 5050 name: manufacturer and serial number are one topic level each, of these characters.
_NAME = r"[A-Za-z0-9_.:-]{1,100}"
_VEHICLE = re.compile(rf"^{_NAME}/{_NAME}(@(2\.0\.0|2\.1\.0|3\.0\.0))?$")


class Settings(BaseSettings):
    """Everything the service can be told; nothing is built until ``create_app`` runs."""

    model_config = SettingsConfigDict(env_prefix="TRAILERPLAN_", extra="ignore")

    host: str = "127.0.0.1"
    port: int = Field(8000, ge=1, le=65535)
    data_dir: Path = Path("data")
    database_url: str = Field(
        "",
        max_length=2000,
        description="sqlite:///PATH or postgresql://USER:PASSWORD@HOST[:PORT]/DB (replicas share one); "
        "default: sqlite under data_dir",
    )
    replica_id: str = Field(
        "",
        max_length=200,
        pattern=r"^[A-Za-z0-9_.:@-]*$",
        description="this server's name among replicas, owner of the work it runs "
        "(default: HOSTNAME:PORT, the same again after a restart)",
    )
    workers: int = Field(default_factory=lambda: max(1, os.cpu_count() or 1), ge=1, le=64)
    queue_size: int = Field(
        16, ge=1, le=100_000, description="plans, jobs and batch missions waiting or running before 503"
    )
    max_body_bytes: int = Field(20_000_000, ge=1024)
    max_map_cells: int = Field(10_000_000, ge=100, le=1_000_000_000)
    max_map_features: int = Field(5_000, ge=1, le=100_000)
    max_map_vertices: int = Field(100_000, ge=4, le=10_000_000)
    default_time_limit: float = Field(5.0, gt=0, le=MAX_TIME_LIMIT)
    max_time_limit: float = Field(60.0, gt=0, le=MAX_TIME_LIMIT)
    api_key: str | None = Field(None, description="when set, every route but /health wants X-API-Key")
    allow_unauthenticated: bool = Field(
        False, description="serve beyond loopback with no API key (trailerplan serve --insecure-no-key)"
    )
    worker_memory_mb: int | None = Field(
        4096,
        ge=768,  # below this a worker cannot even import its libraries
        le=1_048_576,
        description="address-space cap of each planning worker (MiB); 0 or unset: none",
    )
    restart_processes: int = Field(
        2,
        ge=1,
        le=2,
        description="processes a long plan's restarts run in (2: a forked helper beside the worker)",
    )
    upload_cpu_s: float = Field(
        5.0, gt=0, le=3600, description="CPU seconds one map upload may use in its worker before a 422"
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
    max_running_audits: int = Field(2, ge=1, le=1000, description="route audits running at once before 503")
    matrix_job_pairs: int = Field(
        64,
        ge=1,
        le=MAX_MATRIX_PAIRS,
        description="POST /matrix of more ordered pairs than this runs as a job (202, /matrix/jobs/{id})",
    )
    max_running_matrices: int = Field(2, ge=1, le=1000, description="matrix jobs running at once before 503")
    max_audit_moves: int = Field(
        20_000, ge=1, le=60_000, description="edges plus turns one POST /audits may check"
    )
    cluster: str | None = Field(
        None, description="tcp://HOST:PORT of a Dask scheduler that plans instead of the local pool"
    )
    mqtt_url: str | None = Field(
        None, description="mqtt://[USER:PASSWORD@]HOST[:PORT] of the broker that carries VDA 5050 orders"
    )
    mqtt_interface: str = Field(
        "uagv", min_length=1, max_length=100, pattern=r"^[^/#+]+$", description="VDA 5050 interfaceName"
    )
    vda_version: Literal["2.0.0", "2.1.0", "3.0.0"] = Field(
        "2.1.0",
        description="VDA 5050 version for a vehicle when neither the dispatch, `vehicles`, its factsheet "
        "nor its state says",
    )
    vehicles: str = Field(
        "",
        max_length=100_000,
        description="vehicles to follow from start-up, comma-separated MANUFACTURER/SERIAL[@VERSION] "
        "(e.g. acme/tug-7@2.0.0,acme/tug-8)",
    )
    order_ack_timeout_s: float = Field(
        10.0, gt=0, le=3600, description="an order no state mentions within this is unacknowledged (s)"
    )
    dispatch_window_s: float = Field(
        60.0,
        ge=0,
        le=86_400,
        description="the same plan dispatched to the same vehicle within this gives the first order back "
        "(s; 0: never)",
    )
    mqtt_max_message_bytes: int = Field(
        256 * 1024, ge=1024, le=16 * 1024 * 1024, description="a vehicle's message over this is dropped"
    )
    mqtt_reconnect_max_s: int = Field(
        10, ge=1, le=300, description="longest wait between two reconnects to the broker (s)"
    )
    work_lease_s: float = Field(
        15.0,
        ge=1,
        le=3600,
        description="a replica heartbeats its jobs and batches every third of this; work whose heartbeat "
        "is older is a dead replica's, and is marked interrupted (s)",
    )
    requeue_interrupted: bool = Field(
        False,
        description="on start-up (and when a dead replica's work is found) run interrupted jobs, batches "
        "and audits again: a job plans again from its request, a batch resumes from its folder",
    )
    shutdown_grace_s: float = Field(
        30.0,
        ge=0,
        le=3600,
        description="on SIGTERM, how long running plans, jobs and batches may go on before they are "
        "cancelled (and jobs and batches marked interrupted) and the server exits (s)",
    )
    vehicle_persist_s: float = Field(
        1.0, ge=0, le=3600, description="a vehicle's state is stored at most this often (s); orders always"
    )

    @field_validator("api_key")
    @classmethod
    def _key_not_empty(cls, v: str | None) -> str | None:
        # An empty key would let an empty header in: refuse it at start-up.
        if v is not None and not v.strip():
            raise ValueError("TRAILERPLAN_API_KEY is set but empty; unset it or give a key")
        return v

    @field_validator("mqtt_url")
    @classmethod
    def _broker_url(cls, v: str | None) -> str | None:
        # A wrong URL fails at start-up, not at the first dispatch.
        if v is not None:
            from trailerplan.vda5050.mqtt import parse_broker

            try:
                parse_broker(v)
            except ValueError as exc:
                raise ValueError(str(exc)) from None
        return v

    @field_validator("vehicles")
    @classmethod
    def _vehicles_well_formed(cls, v: str) -> str:
        for item in filter(None, (p.strip() for p in v.split(","))):
            if not _VEHICLE.match(item):
                raise ValueError(
                    f"TRAILERPLAN_VEHICLES: {item!r} is not MANUFACTURER/SERIAL[@2.0.0|@2.1.0|@3.0.0]"
                )
        return v

    def followed_vehicles(self) -> list[tuple[str, str, str | None]]:
        """``(manufacturer, serial, version or None)`` of every vehicle ``vehicles`` names."""
        out = []
        for item in filter(None, (p.strip() for p in self.vehicles.split(","))):
            name, _, version = item.partition("@")
            manufacturer, serial = name.split("/")
            out.append((manufacturer, serial, version or None))
        return out

    @field_validator("worker_memory_mb", "plan_retention", mode="before")
    @classmethod
    def _zero_is_none(cls, v: object) -> object:
        return None if v in (0, "0", "") else v

    def unprotected_exposure(self) -> str | None:
        """Why this server must not start as set (``None``: it may).

        Without an API key any web page the user opens can make the browser write maps,
        trains and plans here; on loopback only this machine's browser can, but from a
        network address every browser on that network can. So without a key the server
        listens on loopback only, unless told otherwise.
        """
        if self.api_key is not None or self.allow_unauthenticated or is_loopback(self.host):
            return None
        return (
            f"{self.host} is reachable from the network and no API key is set: "
            "set TRAILERPLAN_API_KEY, serve on 127.0.0.1, or pass --insecure-no-key "
            "(TRAILERPLAN_ALLOW_UNAUTHENTICATED=1) to serve without a key anyway"
        )

    def admission(self) -> Admission:
        """The limits every plan, job and batch mission is admitted under: one place for all three."""
        return Admission(
            max_time_limit=self.max_time_limit,
            default_time_limit=self.default_time_limit,
            max_trailers=self.max_trailers,
            max_missions=self.max_batch_missions,
        )

    @field_validator("database_url")
    @classmethod
    def _database_url(cls, v: str) -> str:
        # A wrong URL fails at start-up with one line, not at the first request.
        if v:
            from trailerplan.service.storage import database_url

            database_url(v)
        return v

    @model_validator(mode="after")
    def _default_replica(self) -> Settings:
        # Stable across restarts of one server, so that its restart finds the work it owned.
        if not self.replica_id:
            self.replica_id = f"{socket.gethostname()}:{self.port}"[:200]
        return self

    def database(self) -> str:
        """The database URL: ``database_url``, or the SQLite file ``trailerplan.db`` in ``data_dir``."""
        return self.database_url or f"sqlite:///{self.data_dir / 'trailerplan.db'}"


def is_loopback(host: str) -> bool:
    """Whether a host to listen on is this machine alone: ``localhost`` or a loopback address.

    Any other name counts as the network: what it resolves to is not looked up.
    """
    if host.lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False
