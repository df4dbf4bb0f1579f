"""The build queue: a ``jobs`` table beside ``analyses``, and the worker.

A job's id is the key of its request: the analysis key of (geometry, depth,
algorithm version) for an exact depth, the deepening key of (geometry,
starting depth, maximum depth, algorithm version) for a request built by the
deepening rule (:mod:`octree_store.deepening`).  A job is submitted at most
once per request; ``analysis_key`` names the stored analysis that serves it.

Life of a job
-------------
``queued`` → ``running`` (claimed, with a lease) → ``ready`` | ``failed``.

* **Claim** is atomic: on SQLite inside ``BEGIN IMMEDIATE`` (one writer at a
  time, across processes), on PostgreSQL with ``SELECT … FOR UPDATE SKIP
  LOCKED`` so that concurrent workers skip each other's rows instead of
  waiting on them.
* **Lease**: the claiming worker owns the job until ``lease_expires``.  A
  heartbeat thread renews the lease and writes progress every
  ``heartbeat_seconds``.  A worker that dies stops renewing; once the lease
  has expired any worker may claim the job again.  After ``max_attempts``
  claims whose workers were lost, the job is failed instead.
* A build that raises fails the job at once with its error (a deterministic
  build would raise again); the worker goes on with the next job.
* A database fault while storing the result (a lock held elsewhere past the
  lock timeout, a lost connection) is not the build's: the job goes back to
  the queue, or, if even that write fails, is reclaimed when its lease expires.
* Every update a worker makes is guarded by its ownership, so a worker that
  lost its lease (it was too slow, not dead) cannot overwrite the new
  owner's progress; it notices at its next progress report and gives up.
  Marking a job ready is the exception: the analysis is content-addressed,
  so whichever build finishes first is as good as any.

Lease clocks are the workers' own clocks (``time.time()``): machines that
share a queue must keep their clocks synchronised to well under a lease.
"""
from __future__ import annotations

import builtins  # the class JobQueue has a method list: its annotations say builtins.list
import contextlib
import logging
import multiprocessing
import os
import signal
import socket
import threading
import time
import uuid
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Any, Protocol, TypedDict

import sqlalchemy as sa
from sqlalchemy.engine import Engine
from sqlalchemy.exc import IntegrityError, SQLAlchemyError

from kinematics import Manipulator
from octree_store import Analysis, analysis_key, build_analysis
from octree_store.deepening import build_verified_analysis
from octree_store.store import AnalysisStore, CorruptAnalysisError, create_tables, make_engine, write_transaction

from . import warmup
from .errors import UnknownManipulator
from .json_types import JSONObject
from .logs import configure_logging
from .settings import Settings

__all__ = ["Builder", "Job", "JobQueue", "LeaseJanitor", "LeaseLost", "NameTaken", "Worker", "WorkerStopping",
           "EmbeddedWorker", "default_owner", "jobs", "stored_or_built", "worker_from_settings", "workers"]

log = logging.getLogger(__name__)

STATUSES = ("queued", "running", "ready", "failed")

metadata = sa.MetaData()

jobs = sa.Table(
    "jobs",
    metadata,
    sa.Column("id", sa.String(64), primary_key=True),
    sa.Column("name", sa.String(200), nullable=True, unique=True),
    sa.Column("geometry", sa.JSON, nullable=False),
    sa.Column("depth", sa.Integer, nullable=False),
    # The deepening rule's deepest depth; NULL: exactly ``depth``.
    sa.Column("max_depth", sa.Integer, nullable=True),
    # The stored analysis serving the job once ready; NULL: the job's id.
    sa.Column("analysis_key", sa.String(64), nullable=True),
    sa.Column("status", sa.String(16), nullable=False, index=True),
    sa.Column("progress", sa.Float, nullable=False, default=0.0),
    sa.Column("stage", sa.String(200), nullable=True),
    sa.Column("error", sa.Text, nullable=True),
    sa.Column("attempts", sa.Integer, nullable=False, default=0),
    sa.Column("lease_owner", sa.String(200), nullable=True),
    # Seconds since the epoch: compared in SQL, identically on every backend.
    sa.Column("lease_expires", sa.Float, nullable=True),
    # The worker (or CLI process) that stored the analysis; NULL when unknown.
    sa.Column("built_by", sa.String(200), nullable=True),
    sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
    sa.Column("updated_at", sa.DateTime(timezone=True), nullable=False),
    sa.Column("started_at", sa.DateTime(timezone=True), nullable=True),
    sa.Column("finished_at", sa.DateTime(timezone=True), nullable=True),
)


# One row per worker process, renewed every heartbeat while it runs (idle or
# building): how the API tells whether any worker is alive.
workers = sa.Table(
    "workers",
    metadata,
    sa.Column("owner", sa.String(200), primary_key=True),
    sa.Column("started_at", sa.Float, nullable=False),
    # Seconds since the epoch, like lease_expires.
    sa.Column("last_seen", sa.Float, nullable=False),
)


def _now() -> datetime:
    return datetime.now(UTC)


class WorkerRow(TypedDict):
    """A row of the worker table."""

    owner: str
    started_at: float
    last_seen: float
    """Seconds since the epoch."""


class FailedColumns(TypedDict):
    """The columns a job takes when it fails."""

    status: str
    error: str
    stage: str
    lease_owner: None
    lease_expires: None
    finished_at: datetime


class EmbeddedStatus(TypedDict):
    """What ``/readyz`` shows of the embedded worker (``EmbeddedWorkerStatus``)."""

    alive: bool
    pid: int | None
    owner: str
    restarts: int
    last_exit_code: int | None


def default_owner() -> str:
    """A worker identity unique across machines and processes."""
    return f"{socket.gethostname()}:{os.getpid()}:{uuid.uuid4().hex[:8]}"


@dataclass(frozen=True)
class Job:
    """One row of the job table."""

    id: str
    name: str | None
    geometry: JSONObject
    depth: int
    status: str
    progress: float
    stage: str | None
    error: str | None
    attempts: int
    lease_owner: str | None
    lease_expires: float | None
    built_by: str | None
    created_at: datetime
    updated_at: datetime
    started_at: datetime | None
    finished_at: datetime | None
    max_depth: int | None = None
    analysis_key: str | None = None

    @property
    def deepest(self) -> int:
        """The deepest depth the job may build."""
        return self.max_depth if self.max_depth is not None else self.depth

    @property
    def served_key(self) -> str:
        """Key of the stored analysis that serves the job (its id until it is known)."""
        return self.analysis_key or self.id


class NameTaken(Exception):
    """The name is already given to another job."""

    def __init__(self, name: str, job_id: str):
        super().__init__(f"name {name!r} is already used by manipulator {job_id}")
        self.name = name
        self.job_id = job_id


class JobQueue:
    """The job table of one database.

    Parameters
    ----------
    engine : Engine
        From :func:`octree_store.store.make_engine` (shared with the store).
    lease_seconds : float
        How long a claim lasts without a heartbeat.
    max_attempts : int
        Claims whose worker was lost before the job is failed.
    """

    def __init__(self, engine: Engine, *, lease_seconds: float = 30.0, max_attempts: int = 3):
        self.engine = engine
        self.lease_seconds = lease_seconds
        self.max_attempts = max_attempts
        create_tables(engine, metadata)

    # -- reading ---------------------------------------------------------
    def _select(self, where=None) -> list[Job]:
        query = sa.select(jobs).order_by(jobs.c.created_at, jobs.c.id)
        if where is not None:
            query = query.where(where)
        with self.engine.connect() as connection:
            return [Job(**row._asdict()) for row in connection.execute(query)]

    def get(self, job_id: str) -> Job | None:
        found = self._select(jobs.c.id == job_id)
        return found[0] if found else None

    def known(self, job_id: str) -> Job:
        """:meth:`get` of a job just written or read.

        Raises
        ------
        UnknownManipulator
            It was deleted (``DELETE /v1/manipulators/{ref}``) meanwhile.
        """
        job = self.get(job_id)
        if job is None:
            raise UnknownManipulator(job_id)
        return job

    def get_many(self, job_ids: list[str]) -> list[Job]:
        """The known jobs among ``job_ids``, oldest first, in one query."""
        return self._select(jobs.c.id.in_(job_ids))

    def find(self, ref: str) -> Job | None:
        """The job whose id, else whose name, is ``ref``."""
        found = self._select(sa.or_(jobs.c.id == ref, jobs.c.name == ref))
        return next((job for job in found if job.id == ref), found[0] if found else None)

    def list(self) -> list[Job]:
        """Every job, oldest first."""
        return self._select()

    def page(self, limit: int, after: tuple[datetime, str] | None = None) -> builtins.list[Job]:
        """At most ``limit`` jobs, oldest first, from just after the job ``after`` = (created_at, id)."""
        query = sa.select(jobs).order_by(jobs.c.created_at, jobs.c.id).limit(limit)
        if after is not None:
            created, job_id = after
            query = query.where(sa.or_(jobs.c.created_at > created,
                                       sa.and_(jobs.c.created_at == created, jobs.c.id > job_id)))
        with self.engine.connect() as connection:
            return [Job(**row._asdict()) for row in connection.execute(query)]

    def delete(self, job_id: str) -> bool:
        """Remove a job whatever its status; whether it was there.

        A worker building it loses its lease at its next progress write
        (every update it makes is guarded by its ownership) and abandons the
        build.
        """
        with write_transaction(self.engine) as connection:
            return connection.execute(jobs.delete().where(jobs.c.id == job_id)).rowcount == 1

    def serving(self, keys: builtins.list[str]) -> set[str]:
        """The keys among ``keys`` that some job is, or is served by."""
        query = sa.select(jobs.c.id, jobs.c.analysis_key).where(
            sa.or_(jobs.c.id.in_(keys), jobs.c.analysis_key.in_(keys)))
        with self.engine.connect() as connection:
            rows = connection.execute(query).all()
        return {key for row in rows for key in (row.id, row.analysis_key) if key in keys}

    def build_seconds(self) -> builtins.list[float]:
        """Seconds from the last claim to ready of every job a worker built (ready, with both times)."""
        query = sa.select(jobs.c.started_at, jobs.c.finished_at).where(
            jobs.c.status == "ready", jobs.c.started_at.is_not(None), jobs.c.finished_at.is_not(None))
        with self.engine.connect() as connection:
            return [max((finished - started).total_seconds(), 0.0) for started, finished in connection.execute(query)]

    def counts(self) -> dict[str, int]:
        """Number of jobs by status (every status present, 0 if none)."""
        query = sa.select(jobs.c.status, sa.func.count()).group_by(jobs.c.status)
        with self.engine.connect() as connection:
            found = dict(connection.execute(query).all())
        return {status: int(found.get(status, 0)) for status in STATUSES}

    # -- submitting ------------------------------------------------------
    def submit(self, job_id: str, geometry: JSONObject, depth: int, *, name: str | None = None,
               status: str = "queued", max_depth: int | None = None) -> tuple[Job, bool]:
        """Add a job unless its id is known; returns the job and whether it is new.

        ``status="ready"`` records an analysis that is already stored.
        ``max_depth`` makes the job deepen from ``depth`` up to it.

        Raises
        ------
        NameTaken
            ``name`` belongs to another job.
        """
        now = _now()
        ready = status == "ready"
        try:
            with write_transaction(self.engine) as connection:
                existing = connection.execute(sa.select(jobs.c.id).where(jobs.c.id == job_id)).first()
                if existing is not None:
                    created = False
                else:
                    connection.execute(jobs.insert().values(
                        id=job_id, name=name, geometry=geometry, depth=depth, max_depth=max_depth, status=status,
                        progress=1.0 if ready else 0.0, stage="ready" if ready else None, attempts=0,
                        created_at=now, updated_at=now, finished_at=now if ready else None))
                    created = True
        except IntegrityError:
            # Lost a race on the id (someone else submitted the same job) or
            # the name is taken; which one decides the answer.
            if self.get(job_id) is None:
                raise self._name_taken(name) from None
            created = False
        return self.known(job_id), created

    def _name_taken(self, name):
        owner = self.find(name) if name else None
        return NameTaken(name, owner.id if owner else "?")

    def set_name(self, job_id: str, name: str, *, take_over: bool = False) -> None:
        """Give ``name`` to a job.

        With ``take_over`` the name is first removed from any other job (the
        server moves its canonical seed name to the current default depth);
        otherwise a name held by another job raises :class:`NameTaken`.
        """
        with write_transaction(self.engine) as connection:
            holder = connection.execute(sa.select(jobs.c.id).where(jobs.c.name == name)).first()
            if holder is not None and holder.id != job_id:
                if not take_over:
                    raise NameTaken(name, holder.id)
                connection.execute(jobs.update().where(jobs.c.id == holder.id).values(name=None))
            connection.execute(jobs.update().where(jobs.c.id == job_id).values(name=name, updated_at=_now()))

    # -- claiming and leases ---------------------------------------------
    def claim(self, owner: str) -> Job | None:
        """Take the oldest claimable job for ``owner``, or ``None`` if there is none.

        Claimable: queued, or running with an expired lease (its worker is
        presumed dead).  A job whose workers were lost ``max_attempts``
        times is failed instead of claimed.
        """
        while True:
            now = time.time()
            claimable = sa.or_(jobs.c.status == "queued",
                               sa.and_(jobs.c.status == "running", jobs.c.lease_expires < now))
            query = (sa.select(jobs.c.id, jobs.c.status, jobs.c.attempts).where(claimable)
                     .order_by(jobs.c.created_at, jobs.c.id).limit(1)
                     # Rendered as FOR UPDATE SKIP LOCKED on PostgreSQL and
                     # dropped on SQLite, where BEGIN IMMEDIATE serialises.
                     .with_for_update(skip_locked=True))
            with write_transaction(self.engine) as connection:
                row = connection.execute(query).first()
                if row is None:
                    return None
                stamp = _now()
                if row.status == "running" and row.attempts >= self.max_attempts:
                    log.warning("job %s: %d workers lost, giving up", row.id, row.attempts)
                    connection.execute(jobs.update().where(jobs.c.id == row.id).values(
                        updated_at=stamp, **self._abandoned(row.attempts)))
                    continue
                connection.execute(jobs.update().where(jobs.c.id == row.id).values(
                    status="running", attempts=row.attempts + 1, lease_owner=owner,
                    lease_expires=now + self.lease_seconds, progress=0.0, stage="claimed",
                    error=None, started_at=stamp, updated_at=stamp))
            return self.get(row.id)

    def _abandoned(self, attempts: int) -> FailedColumns:
        return self._failed(f"abandoned after {attempts} attempts: each worker stopped renewing its lease "
                            "(crashed or killed)")

    def reclaim_expired(self) -> int:
        """Put every running job whose lease expired back in the queue; returns how many.

        Its worker is presumed dead.  A job whose workers were lost
        ``max_attempts`` times is failed instead.  Any process may call this
        (the API does, periodically), so that a dead worker's job shows as
        queued, and is claimed by the next live worker, whoever runs.
        """
        now = time.time()
        expired = sa.and_(jobs.c.status == "running", jobs.c.lease_expires < now)
        with write_transaction(self.engine) as connection:
            rows = connection.execute(sa.select(jobs.c.id, jobs.c.attempts, jobs.c.lease_owner)
                                      .where(expired).with_for_update(skip_locked=True)).all()
            stamp = _now()
            for row in rows:
                values: Mapping[str, object]
                if row.attempts >= self.max_attempts:
                    log.warning("job %s: %d workers lost, giving up", row.id, row.attempts)
                    values = self._abandoned(row.attempts)
                else:
                    log.warning("job %s: the lease of %s expired; back in the queue", row.id, row.lease_owner)
                    values = {"status": "queued", "lease_owner": None, "lease_expires": None, "progress": 0.0,
                              "stage": None}
                connection.execute(jobs.update().where(jobs.c.id == row.id, expired).values(
                    updated_at=stamp, **values))
        return len(rows)

    def expire_owner(self, owner: str) -> int:
        """End the leases of a worker known to be dead, then reclaim its jobs at once.

        Unlike :meth:`release` the attempt counts: a build that kills its
        worker every time is failed after ``max_attempts``.
        """
        with write_transaction(self.engine) as connection:
            connection.execute(jobs.update().where(jobs.c.lease_owner == owner, jobs.c.status == "running")
                               .values(lease_expires=0.0))
        self.forget_worker(owner)
        return self.reclaim_expired()

    def count_queued(self) -> int:
        """Jobs waiting for a worker."""
        with self.engine.connect() as connection:
            return int(connection.execute(sa.select(sa.func.count()).where(jobs.c.status == "queued")).scalar_one())

    # -- worker presence -------------------------------------------------
    def beat(self, owner: str, started_at: float) -> None:
        """Record that worker ``owner`` is alive now."""
        now = time.time()
        with write_transaction(self.engine) as connection:
            updated = connection.execute(workers.update().where(workers.c.owner == owner).values(last_seen=now))
            if updated.rowcount == 0:
                connection.execute(workers.insert().values(owner=owner, started_at=started_at, last_seen=now))

    def forget_worker(self, owner: str) -> None:
        """Remove a worker's presence (it stopped, or is known dead)."""
        with write_transaction(self.engine) as connection:
            connection.execute(workers.delete().where(workers.c.owner == owner))

    def live_workers(self) -> builtins.list[WorkerRow]:
        """Workers seen within a lease, oldest first: ``{owner, started_at, last_seen}``."""
        since = time.time() - self.lease_seconds
        query = (sa.select(workers).where(workers.c.last_seen >= since)
                 .order_by(workers.c.started_at, workers.c.owner))
        with self.engine.connect() as connection:
            return [WorkerRow(owner=row.owner, started_at=row.started_at, last_seen=row.last_seen)
                    for row in connection.execute(query)]

    def prune_workers(self) -> int:
        """Forget workers not seen for a lease (dead); returns how many."""
        since = time.time() - self.lease_seconds
        with write_transaction(self.engine) as connection:
            return connection.execute(workers.delete().where(workers.c.last_seen < since)).rowcount

    def _update_owned(self, job_id: str, owner: str, **values) -> bool:
        """Update a job only while ``owner`` still holds its lease."""
        with write_transaction(self.engine) as connection:
            result = connection.execute(
                jobs.update()
                .where(jobs.c.id == job_id, jobs.c.lease_owner == owner, jobs.c.status == "running")
                .values(updated_at=_now(), **values))
            return result.rowcount == 1

    def heartbeat(self, job_id: str, owner: str, progress: float, stage: str | None) -> bool:
        """Renew the lease and record progress; False if the lease was lost."""
        return self._update_owned(job_id, owner, lease_expires=time.time() + self.lease_seconds,
                                  progress=min(max(float(progress), 0.0), 1.0), stage=stage)

    @staticmethod
    def _failed(error: str) -> FailedColumns:
        return {"status": "failed", "error": error[:10_000], "stage": "failed", "lease_owner": None,
                "lease_expires": None, "finished_at": _now()}

    def fail(self, job_id: str, owner: str, error: str) -> bool:
        """Mark an owned job failed with ``error``."""
        return self._update_owned(job_id, owner, **self._failed(error))

    def mark_failed(self, job_id: str, error: str) -> None:
        """Mark a job failed whoever holds it (a build outside the queue failed)."""
        with write_transaction(self.engine) as connection:
            connection.execute(jobs.update().where(jobs.c.id == job_id).values(
                updated_at=_now(), **self._failed(error)))

    def release(self, job_id: str, owner: str) -> bool:
        """Give an owned job back to the queue, without counting the attempt.

        For a worker asked to stop: its interrupted build is not a failure.
        """
        return self._update_owned(job_id, owner, status="queued", attempts=jobs.c.attempts - 1,
                                  lease_owner=None, lease_expires=None, progress=0.0, stage=None)

    def release_owner(self, owner: str) -> int:
        """Release every job held by ``owner`` (a worker that was terminated)."""
        held = self._select(sa.and_(jobs.c.lease_owner == owner, jobs.c.status == "running"))
        return sum(self.release(job.id, owner) for job in held)

    def mark_ready(self, job_id: str, built_by: str | None = None, analysis_key: str | None = None) -> None:
        """Record that the analysis of ``job_id`` is stored.

        ``built_by`` names the process that built it (a worker's owner
        identity); ``None`` leaves the record as it is, for a caller that
        found the analysis already stored.  ``analysis_key`` names the
        stored analysis that serves the job (``None`` leaves it as it is).
        """
        stamp = _now()
        builder = {} if built_by is None else {"built_by": built_by}
        if analysis_key is not None:
            builder["analysis_key"] = analysis_key
        with write_transaction(self.engine) as connection:
            connection.execute(jobs.update().where(jobs.c.id == job_id).values(
                status="ready", progress=1.0, stage="ready", error=None, lease_owner=None,
                lease_expires=None, updated_at=stamp, finished_at=stamp, **builder))

    def requeue(self, job_id: str) -> None:
        """Queue a job again from scratch (its stored analysis was lost or corrupt)."""
        with write_transaction(self.engine) as connection:
            connection.execute(jobs.update().where(jobs.c.id == job_id).values(
                status="queued", progress=0.0, stage=None, error=None, attempts=0, lease_owner=None,
                lease_expires=None, built_by=None, analysis_key=None, updated_at=_now(), finished_at=None))


class LeaseLost(Exception):
    """Another worker owns the job now; this build is abandoned."""


class WorkerStopping(Exception):
    """The worker was asked to stop; the job goes back to the queue."""


Builder = Callable[[Manipulator, int, Callable[[float, str], None]], Analysis]
"""``builder(geometry, depth, progress) -> Analysis``, like :func:`build_analysis`."""


def stored_or_built(store: AnalysisStore, builder: Builder) -> Builder:
    """``builder`` behind the store: an analysis already stored (by its content key) is loaded, not built."""
    def build(geometry: Manipulator, depth: int, progress: Callable[[float, str], None]) -> Analysis:
        try:
            stored = store.load(analysis_key(geometry, depth))
        except CorruptAnalysisError:
            stored = None
        return stored if stored is not None else builder(geometry, depth, progress)
    return build


class _StopFlag(Protocol):
    def is_set(self) -> bool: ...
    def set(self) -> None: ...
    def wait(self, timeout: float | None = None) -> bool: ...


PROGRESS_SECONDS = 1.0
"""How soon a new progress report of a build reaches the job table (and GET /v1/manipulators/{ref})."""


class _LeaseKeeper:
    """Heartbeat thread of one claimed job, and the build's progress callback.

    The build runs in the worker's thread and reports progress here; the
    thread writes the latest report within ``PROGRESS_SECONDS`` of a change,
    and renews the lease every ``interval`` seconds either way, so a fast
    stream of reports costs at most one write a second.  A write that finds
    the job no longer ours (another worker's lease, or the manipulator
    deleted) ends the build at its next report.
    """

    def __init__(self, queue: JobQueue, job: Job, owner: str, interval: float, stop: _StopFlag):
        self.queue, self.job, self.owner, self.interval, self.stop_flag = queue, job, owner, interval, stop
        self.latest = (0.0, "claimed")
        self.lost = False
        self._done = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"lease-{job.id[:8]}", daemon=True)

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._done.set()
        self._thread.join()

    def _run(self):
        written, renewed = self.latest, time.monotonic()
        while not self._done.wait(min(PROGRESS_SECONDS, self.interval)):
            if self.latest == written and time.monotonic() - renewed < self.interval:
                continue
            try:
                latest = self.latest
                if not self.queue.heartbeat(self.job.id, self.owner, *latest):
                    log.warning("job %s: lease lost (another worker, or the manipulator was deleted)", self.job.id)
                    self.lost = True
                    return
                written, renewed = latest, time.monotonic()
            except SQLAlchemyError:
                # A database hiccup: keep trying; the lease has slack.
                log.exception("job %s: heartbeat failed", self.job.id)

    def progress(self, fraction: float, stage: str) -> None:
        if self.lost:
            raise LeaseLost(self.job.id)
        if self.stop_flag.is_set():
            raise WorkerStopping(self.job.id)
        self.latest = (fraction, stage)


class _Periodic:
    """Calls ``action`` now and then every ``interval`` seconds in a daemon thread, until stopped.

    A database error is logged and the next call tried: presence and
    reclaiming are best effort, and a lease has slack.
    """

    def __init__(self, interval: float, action: Callable[[], Any], name: str):
        self.interval, self.action = interval, action
        self._stopped = threading.Event()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)

    def start(self) -> _Periodic:
        self._thread.start()
        return self

    def _run(self) -> None:
        while True:
            try:
                self.action()
            except SQLAlchemyError:
                log.exception("%s failed; trying again", self._thread.name)
            if self._stopped.wait(self.interval):
                return

    def stop(self) -> None:
        self._stopped.set()
        self._thread.join()


class Worker:
    """Claims jobs, builds their analyses, stores them, marks them ready.

    Parameters
    ----------
    queue : JobQueue
    store : AnalysisStore
    builder : callable, optional
        ``builder(geometry, depth, progress) -> Analysis``, one depth; by
        default :func:`octree_store.build.build_analysis`.  A job that
        deepens calls it depth after depth (the deepening rule), loading
        instead the depths already stored.
    owner : str, optional
        Identity written on claimed jobs; unique by default.
    heartbeat_seconds, poll_seconds : float
    stop : Event-like, optional
        ``threading.Event`` or ``multiprocessing.Event``; setting it makes
        :meth:`run` return and gives a build in progress back to the queue.
    compile_ahead : bool
        When :meth:`run` starts, compile the slowest kernels in a second
        process (:mod:`service.warmup`; it only loads them once numba's
        cache holds them).
    """

    def __init__(self, queue: JobQueue, store: AnalysisStore, *, builder: Builder = build_analysis,
                 owner: str | None = None, heartbeat_seconds: float = 5.0, poll_seconds: float = 1.0,
                 stop: _StopFlag | None = None, compile_ahead: bool = False):
        self.queue = queue
        self.store = store
        self.builder = builder
        self.owner = owner or default_owner()
        self.heartbeat_seconds = heartbeat_seconds
        self.poll_seconds = poll_seconds
        self.stop_flag: _StopFlag = stop if stop is not None else threading.Event()
        self.started_at = time.time()
        self.compile_ahead = compile_ahead

    def run_once(self) -> Job | None:
        """Claim and process one job; the job as it ended, or None if idle."""
        job = self.queue.claim(self.owner)
        if job is None:
            return None
        log.info("worker %s: job %s (depth %d, attempt %d)", self.owner, job.id, job.depth, job.attempts)
        if job.deepest == job.depth and self._already_stored(job.id):
            self.queue.mark_ready(job.id)
            return self.queue.get(job.id)
        with _LeaseKeeper(self.queue, job, self.owner, self.heartbeat_seconds, self.stop_flag) as keeper:
            try:
                geometry = Manipulator.from_dict(job.geometry)
                analysis, _ = build_verified_analysis(geometry, job.depth, job.deepest, keeper.progress,
                                                      build=stored_or_built(self.store, self.builder))
                # An exact depth's job is its analysis' key; a deepening job takes any depth of its range.
                allowed = ({job.id} if job.deepest == job.depth
                           else {analysis_key(geometry, d) for d in range(job.depth, job.deepest + 1)})
                if analysis.key not in allowed:
                    raise RuntimeError(f"the builder returned analysis {analysis.key}, not {job.id} "
                                       "(nor one of the depths it deepens to)")
                if self.queue.get(job.id) is None:
                    raise LeaseLost(job.id)  # deleted while it was built: nothing to store
                # A loaded analysis is saved again only when deepening added its record to the summary.
                if self.store.summaries([analysis.key]).get(analysis.key) != analysis.summary:
                    self.store.save(analysis, name=job.name)
                self.queue.mark_ready(job.id, built_by=self.owner, analysis_key=analysis.key)
                log.info("worker %s: job %s ready", self.owner, job.id)
            except LeaseLost:
                log.warning("worker %s: abandoned job %s (lease lost, or the manipulator deleted)", self.owner, job.id)
            except WorkerStopping:
                self.queue.release(job.id, self.owner)
                log.info("worker %s: stopping, job %s back in the queue", self.owner, job.id)
            except SQLAlchemyError:
                # The database failed (locked past the timeout, unreachable),
                # not the build: the job is not failed but given back, or,
                # if even that fails, reclaimed once its lease expires.
                log.exception("worker %s: could not store job %s; back in the queue", self.owner, job.id)
                with contextlib.suppress(SQLAlchemyError):
                    self.queue.release(job.id, self.owner)
            except Exception as error:  # any build error fails the job, not the worker (logged: BLE001 allows it)
                log.exception("worker %s: job %s failed", self.owner, job.id)
                self.queue.fail(job.id, self.owner, f"{type(error).__name__}: {error}")
        return self.queue.get(job.id)

    def _already_stored(self, key: str) -> bool:
        # Another process (the CLI's analyze, say) may have built it already.
        try:
            return self.store.load(key) is not None
        except CorruptAnalysisError:
            return False

    def run(self, *, exit_when_idle: bool = False, should_continue: Callable[[], bool] | None = None) -> int:
        """Process jobs until stopped; returns how many jobs were processed.

        ``exit_when_idle`` returns as soon as the queue is empty;
        ``should_continue`` is polled between jobs (e.g. the parent is alive).
        """
        done = 0
        # On a machine's first run, the kernels a first build needs last compile meanwhile on the other core.
        with warmup.compiling_ahead(self.compile_ahead):
            presence = _Periodic(self.heartbeat_seconds, self._beat, f"presence-{self.owner[-8:]}").start()
            try:
                while not self.stop_flag.is_set() and (should_continue is None or should_continue()):
                    try:
                        job = self.run_once()
                    except SQLAlchemyError:
                        log.exception("worker %s: database error, retrying", self.owner)
                        job = None
                    if job is not None:
                        done += 1
                        continue
                    if exit_when_idle:
                        break
                    self.stop_flag.wait(self.poll_seconds)
            finally:
                presence.stop()
                with contextlib.suppress(SQLAlchemyError):
                    self.queue.forget_worker(self.owner)
        return done

    def _beat(self) -> None:
        self.queue.beat(self.owner, self.started_at)

    def stop(self) -> None:
        self.stop_flag.set()


def worker_from_settings(settings: Settings, *, stop: _StopFlag | None = None, owner: str | None = None,
                         builder: Builder = build_analysis) -> Worker:
    """A worker on the database and leases that ``settings`` describe."""
    engine = make_engine(settings.database_url, lock_timeout=settings.database_lock_timeout)
    return Worker(JobQueue(engine, lease_seconds=settings.lease_seconds, max_attempts=settings.max_attempts),
                  AnalysisStore(engine=engine), builder=builder, owner=owner,
                  heartbeat_seconds=settings.heartbeat_seconds, poll_seconds=settings.poll_seconds, stop=stop,
                  compile_ahead=settings.compile_ahead)


def _embedded_worker_main(settings_data: dict, stop, owner: str, parent_pid: int) -> None:
    # Runs in a spawned process: nothing is inherited but these arguments.
    # A terminal's Ctrl-C reaches the whole process group; the API stops this process through ``stop``.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    settings = Settings(**settings_data)
    configure_logging(logging.INFO, settings.log_format)
    worker = worker_from_settings(settings, stop=stop, owner=owner)
    # Exit with the API process even when it is killed without a goodbye.
    worker.run(should_continue=lambda: os.getppid() == parent_pid)


class _PipeStopFlag:
    """A stop flag across a spawned process, on a pipe: the API sets it, the worker reads it.

    Not a ``multiprocessing.Event``: that is five named semaphores, which
    only their finalizers release, and uvicorn ends a graceful SIGTERM
    shutdown by re-raising the signal, so the process dies without them and
    the resource tracker warns of leaked semaphores.  A pipe is two file
    descriptors, which the kernel closes.  Set once, it stays set: the byte
    written is never read.
    """

    def __init__(self, context):
        self._reader, self._writer = context.Pipe(duplex=False)

    def set(self) -> None:
        self._writer.send_bytes(b"stop")

    def is_set(self) -> bool:
        return self._reader.poll(0)

    def wait(self, timeout: float | None = None) -> bool:
        return self._reader.poll(timeout)


class EmbeddedWorker:
    """A supervised worker in a child process of the API, so that a build
    (CPU-bound, holding the GIL for long stretches) never delays a request.

    A thread of the API watches the child.  When it dies without being
    asked to stop (killed, out of memory), the death is logged, its jobs are
    reclaimed at once (the attempt counts, see :meth:`JobQueue.expire_owner`)
    and a new child is started after a backoff: ``min_backoff`` seconds,
    doubling with each death up to ``max_backoff``, back to the minimum once a
    child has lived ``stable_seconds``.
    """

    def __init__(self, settings: Settings, *, grace_seconds: float = 10.0, min_backoff: float = 1.0,
                 max_backoff: float = 60.0, stable_seconds: float = 60.0):
        self.settings = settings
        self.grace_seconds = grace_seconds
        self.min_backoff, self.max_backoff, self.stable_seconds = min_backoff, max_backoff, stable_seconds
        self.restarts = 0
        self.last_exit_code: int | None = None
        self._context = multiprocessing.get_context("spawn")
        self._stop = _PipeStopFlag(self._context)
        self._stopping = threading.Event()
        self._engine = make_engine(settings.database_url, lock_timeout=settings.database_lock_timeout)
        self._queue = JobQueue(self._engine, lease_seconds=settings.lease_seconds,
                               max_attempts=settings.max_attempts)
        self._process = self._spawn()
        self._supervisor = threading.Thread(target=self._supervise, name="embedded-worker-supervisor",
                                            daemon=True)

    def _spawn(self):
        self.owner = f"{default_owner()}:embedded"
        self._born = time.monotonic()
        return self._context.Process(
            target=_embedded_worker_main, name="assembly-modes-worker", daemon=True,
            args=(self.settings.model_dump(), self._stop, self.owner, os.getpid()))

    @property
    def pid(self) -> int | None:
        return self._process.pid

    @property
    def alive(self) -> bool:
        return self._process.is_alive()

    def start(self) -> EmbeddedWorker:
        self._process.start()
        self._supervisor.start()
        return self

    def _supervise(self) -> None:
        backoff = self.min_backoff
        while not self._stopping.is_set():
            self._process.join(0.2)  # joining also reaps a dead child: no zombie
            if self._process.is_alive() or self._stopping.is_set():
                continue
            self.last_exit_code = self._process.exitcode
            lived = time.monotonic() - self._born
            if lived >= self.stable_seconds:
                backoff = self.min_backoff
            log.error("embedded worker %s (pid %s) died with exit code %s after %.1f s; restarting it in %.1f s",
                      self.owner, self._process.pid, self.last_exit_code, lived, backoff)
            try:
                reclaimed = self._queue.expire_owner(self.owner)
                if reclaimed:
                    log.warning("embedded worker %s: %d job(s) back in the queue", self.owner, reclaimed)
            except SQLAlchemyError:
                # Its leases then expire on their own and are reclaimed later.
                log.exception("embedded worker %s: could not reclaim its jobs", self.owner)
            if self._stopping.wait(backoff):
                return
            backoff = min(2 * backoff, self.max_backoff)
            self._process = self._spawn()
            self._process.start()
            self.restarts += 1
            log.warning("embedded worker restarted as %s (pid %s), restart %d", self.owner, self._process.pid,
                        self.restarts)

    def status(self) -> EmbeddedStatus:
        """What ``/readyz`` shows of the embedded worker."""
        return {"alive": self.alive, "pid": self.pid, "owner": self.owner, "restarts": self.restarts,
                "last_exit_code": self.last_exit_code}

    def stop(self) -> None:
        """Ask the worker to stop; terminate it if it does not within the grace period.

        A build in progress goes back to the queue either way.
        """
        self._stopping.set()
        if self._supervisor.is_alive():
            self._supervisor.join()
        self._stop.set()
        if self._process.pid is not None:
            self._process.join(self.grace_seconds)
            if self._process.is_alive():
                self._process.terminate()
                self._process.join(5)
        try:
            self._queue.release_owner(self.owner)
            self._queue.forget_worker(self.owner)
        finally:
            self._engine.dispose()


class LeaseJanitor:
    """Reclaims expired leases and forgets dead workers, every ``interval`` seconds, in the API process.

    Workers reclaim too, as they claim; the API does it as well so that a
    job whose worker died shows as queued, not ``running``, even while no
    worker runs, and is taken by the next worker to start.
    """

    def __init__(self, queue: JobQueue, interval: float):
        self.queue = queue
        self._periodic = _Periodic(interval, self._sweep, "lease-janitor")

    def _sweep(self) -> None:
        self.queue.reclaim_expired()
        self.queue.prune_workers()

    def start(self) -> LeaseJanitor:
        self._periodic.start()
        return self

    def stop(self) -> None:
        self._periodic.stop()
