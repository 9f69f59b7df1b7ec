"""Work the server runs in the background: async planning jobs, fleet batches, audits, matrices.

A job is one ``POST /plan`` body run without holding the request open; its
progress comes from the worker through its :class:`~trailerplan.service.pool.Control`. A batch is a fleet
document run mission by mission through the same pool, written to
``data_dir/batches/ID/`` in the layout ``trailerplan batch`` writes, with the
same summary after every mission. Both are kept in memory (a restart forgets
running work; finished plans are in SQLite, finished batches on disk).
"""

from __future__ import annotations

import asyncio
import json
import threading
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from trailerplan.fleet.jobs import PlanJob
from trailerplan.service.pool import Control
from trailerplan.service.storage import FINAL, NotFound, WorkRow

# FINAL: the statuses after which work runs no more (one definition, in storage.py).
__all__ = [
    "FINAL",
    "AuditTask",
    "BatchTask",
    "MatrixTask",
    "PlanTask",
    "TaskRegistry",
    "audit_row_view",
    "batch_row_view",
    "job_row_view",
    "job_view",
]


@dataclass(eq=False)
class PlanTask:
    """One async planning job (mutable: the server updates it as the work goes)."""

    id: str
    job: PlanJob
    cancel: Control
    created: float = field(default_factory=time.time)
    status: str = "queued"
    plan_id: str | None = None
    error: dict[str, Any] | None = None
    reason: str | None = None
    finished: float | None = None
    task: asyncio.Task | None = None

    def view(self) -> dict[str, Any]:
        """The job as ``GET /jobs/{id}`` shows it."""
        box = self.cancel.progress
        status = self.status
        if status == "queued" and box:
            status = "running"  # the worker has picked it up
        return job_view(
            self.id, status, self.created, self.finished, box, self.plan_id, self.error, self.reason
        )

    def result(self) -> dict[str, Any]:
        """What the job's row keeps of its end."""
        return {"plan_id": self.plan_id, "error": self.error}


def job_view(
    ident: str,
    status: str,
    created: float,
    finished: float | None,
    box: dict[str, Any],
    plan_id: str | None,
    error: dict[str, Any] | None,
    reason: str | None,
) -> dict[str, Any]:
    """A job as ``GET /jobs/{id}`` shows it, from what runs here or from its row."""
    end = finished or time.time()
    return {
        "id": ident,
        "status": status,
        "created": created,
        "elapsed_s": round(max(0.0, end - created), 3),
        "progress": {
            "stage": box.get("stage"),
            "planning_s": box.get("elapsed_s"),
            "motions_tried": box.get("motions_tried"),
            "best_length_m": box.get("best_length_m"),
            "lower_bound_m": box.get("lower_bound_m"),
        },
        "plan_id": plan_id,
        "plan_url": f"/plans/{plan_id}" if plan_id else None,
        "error": error,
        "reason": reason,
    }


def job_row_view(row: WorkRow) -> dict[str, Any]:
    """A job as its row in the store says (it runs on another replica, or ran before a restart)."""
    r = row.result
    return job_view(
        row.id,
        row.status,
        row.created,
        row.finished,
        row.progress,
        r.get("plan_id"),
        r.get("error"),
        row.reason,
    )


@dataclass(eq=False)
class FolderTask:
    """Background work written to a folder, in ``total`` parts (a batch's missions, an audit's moves)."""

    id: str
    folder: Path
    total: int
    created: float = field(default_factory=time.time)
    status: str = "queued"
    done: int = 0
    error: str | None = None
    reason: str | None = None
    finished: float | None = None
    task: asyncio.Task | None = None


@dataclass(eq=False)
class BatchTask(FolderTask):
    """One fleet batch run by the server.

    Attributes:
        cancel: Set when the batch is cancelled (by the client, or the shutdown's cut):
            no further mission starts, and every running mission's worker stops.
    """

    cancel: Control = field(default_factory=Control)

    def summary(self) -> dict[str, Any] | None:
        """The latest summary written, if any."""
        return _batch_summary(self.folder)

    def view(self) -> dict[str, Any]:
        """The batch as ``GET /batches/{id}`` shows it, run here or read from its row."""
        summary = _batch_summary(self.folder)
        done = self.done
        if summary is not None:
            # Missions kept from before a restart count as done too: the summary knows them.
            done = max(done, self.total - int(summary.get("counts", {}).get("pending", 0)))
        return {
            "id": self.id,
            "status": self.status,
            "created": self.created,
            "missions": self.total,
            "done": done,
            "error": self.error,
            "reason": self.reason,
            "summary": summary,
        }


def _batch_summary(folder: Path) -> dict[str, Any] | None:
    path = folder / "summary.json"
    return json.loads(path.read_text()) if path.exists() else None


def batch_row_view(row: WorkRow, folder: Path) -> dict[str, Any]:
    """A batch as its row says (on another replica, or before a restart); its files are in ``folder``."""
    total = int(row.progress.get("missions", len(row.request.get("missions", []))))
    return BatchTask(row.id, folder, total, **_row_state(row)).view()


@dataclass(eq=False)
class AuditTask(FolderTask):
    """One route audit run by the server, written to ``folder`` as ``trailerplan audit`` writes it."""

    def summary(self) -> dict[str, Any] | None:
        """The audit's summary, once it is written."""
        return _audit_summary(self.folder, self.status)

    def view(self) -> dict[str, Any]:
        """The audit as ``GET /audits/{id}`` shows it, run here or read from its row."""
        ident, status = self.id, self.status
        results = (
            {
                name: f"/audits/{ident}/{name}"
                for name in ("audit.json", "audit.csv", "audit.geojson", "report.html")
            }
            if status == "done"
            else None
        )
        return {
            "id": ident,
            "status": status,
            "created": self.created,
            "moves": self.total,
            "done": self.done,
            "error": self.error,
            "reason": self.reason,
            "summary": _audit_summary(self.folder, status),
            "results": results,
        }


def _audit_summary(folder: Path, status: str) -> dict[str, Any] | None:
    path = folder / "audit.json"
    return json.loads(path.read_text())["summary"] if status == "done" and path.exists() else None


def audit_row_view(row: WorkRow, folder: Path) -> dict[str, Any]:
    """An audit as its row says; its files are in ``folder``."""
    return AuditTask(row.id, folder, int(row.progress.get("moves", 0)), **_row_state(row)).view()


def _row_state(row: WorkRow) -> dict[str, Any]:
    """A folder task's state fields as a work row holds them (its status in the task's words)."""
    return {
        "created": row.created,
        "status": _failed(row.status),
        "done": int(row.progress.get("done", 0)),
        "error": row.result.get("error"),
        "reason": row.reason,
    }


def _failed(status: str) -> str:
    # A batch's or an audit's ``failed`` is the store's ``error`` (durable.finish).
    return "failed" if status == "error" else status


@dataclass(eq=False)
class MatrixTask(FolderTask):
    """One distance matrix run as a job, its pairs counted as they come; ``matrix.json`` once done.

    Attributes:
        stop: Set when the job is cancelled: no further pair starts.
    """

    stop: threading.Event = field(default_factory=threading.Event)

    def result(self) -> dict[str, Any] | None:
        """The matrix (``POST /matrix``'s answer), once the job is done."""
        path = self.folder / "matrix.json"
        return json.loads(path.read_text()) if self.status == "done" and path.exists() else None

    def view(self) -> dict[str, Any]:
        """The job as ``GET /matrix/jobs/{id}`` shows it: progress is pairs done of all."""
        end = self.finished or time.time()
        return {
            "id": self.id,
            "status": self.status,
            "created": self.created,
            "elapsed_s": round(end - self.created, 3),
            "pairs": self.total,
            "done": self.done,
            "progress": round(self.done / self.total, 4) if self.total else 1.0,
            "error": self.error,
            "matrix": self.result(),
        }


class TaskRegistry:
    """Jobs, batches, audits and matrix jobs by id, the oldest finished dropped past ``capacity``."""

    def __init__(self, capacity: int):
        self.capacity = capacity
        self.jobs: dict[str, PlanTask] = {}
        self.batches: dict[str, BatchTask] = {}
        self.audits: dict[str, AuditTask] = {}
        self.matrices: dict[str, MatrixTask] = {}

    def add_matrix(self, task: MatrixTask) -> None:
        """Remember a matrix job."""
        self._make_room(self.matrices)
        self.matrices[task.id] = task

    def matrix(self, ident: str) -> MatrixTask:
        """A matrix job by id.

        Raises:
            NotFound: no such matrix job.
        """
        if ident not in self.matrices:
            raise NotFound("matrix job", ident)
        return self.matrices[ident]

    @staticmethod
    def new_id() -> str:
        """A fresh id."""
        return uuid.uuid4().hex

    def add_job(self, task: PlanTask) -> None:
        """Remember a job (forgetting the oldest finished one if full)."""
        self._make_room(self.jobs)
        self.jobs[task.id] = task

    def add_batch(self, task: BatchTask) -> None:
        """Remember a batch."""
        self._make_room(self.batches)
        self.batches[task.id] = task

    def add_audit(self, task: AuditTask) -> None:
        """Remember an audit."""
        self._make_room(self.audits)
        self.audits[task.id] = task

    def audit(self, ident: str) -> AuditTask:
        """An audit by id.

        Raises:
            NotFound: no such audit.
        """
        if ident not in self.audits:
            raise NotFound("audit", ident)
        return self.audits[ident]

    def job(self, ident: str) -> PlanTask:
        """A job by id.

        Raises:
            NotFound: no such job (or it was forgotten).
        """
        if ident not in self.jobs:
            raise NotFound("job", ident)
        return self.jobs[ident]

    def batch(self, ident: str) -> BatchTask:
        """A batch by id.

        Raises:
            NotFound: no such batch.
        """
        if ident not in self.batches:
            raise NotFound("batch", ident)
        return self.batches[ident]

    def _make_room(self, table: dict[str, Any]) -> None:
        if len(table) < self.capacity:
            return
        done = sorted((t for t in table.values() if t.finished is not None), key=lambda t: t.finished)
        for t in done[: len(table) - self.capacity + 1]:
            del table[t.id]

    def running(self) -> set[asyncio.Task]:
        """The asyncio tasks of every job, batch, audit and matrix not ended yet."""
        tables: list[dict[str, Any]] = [self.jobs, self.batches, self.audits, self.matrices]
        tasks = (t.task for table in tables for t in table.values())
        return {t for t in tasks if t is not None and not t.done()}

    def cancel_all(self) -> None:
        """Cancel every running job, batch, audit and matrix (at shutdown)."""
        tasks: list[PlanTask | BatchTask | AuditTask | MatrixTask] = [
            *self.jobs.values(),
            *self.batches.values(),
            *self.audits.values(),
            *self.matrices.values(),
        ]
        for t in tasks:
            if isinstance(t, MatrixTask):
                t.stop.set()
            if t.task is not None and not t.task.done():
                t.task.cancel()
