"""Persistent cache of analyses (SQLAlchemy 2, any database URL).

An analysis is stored as one row of the table ``analyses``: its metadata as
columns and JSON, its arrays as one ``np.savez_compressed`` blob.  Arrays are
read back with ``allow_pickle=False``, so a row can never execute code, and
the blob's sha256 is checked before it is decoded.

Corruption policy
-----------------
:meth:`AnalysisStore.load` returns ``None`` when the key is not stored.  When
the row is stored but unusable (checksum mismatch, undecodable blob, metadata
that does not hash to its key, arrays ``Analysis.from_arrays`` rejects), the
row is deleted and :class:`CorruptAnalysisError` is raised, so that the
caller knows to rebuild instead of silently treating it as a cache miss.

Concurrency
-----------
Several processes may share one database.  On SQLite the engine runs in WAL
mode (readers never block the writer) with a busy timeout, and every write
takes the write lock up front (``BEGIN IMMEDIATE``): a deferred transaction
that reads and then writes can fail at once with SQLITE_BUSY when another
process commits in between, whatever the timeout.  The same helpers
(:func:`make_engine`, :func:`write_transaction`, :func:`create_tables`) serve
the job queue of the service, which lives in the same database.
"""
from __future__ import annotations

import contextlib
import hashlib
import io
import logging
import sqlite3
import time
import zipfile
import zlib
from collections.abc import Iterator
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Any, NoReturn

import numpy as np
import sqlalchemy as sa
from sqlalchemy import event
from sqlalchemy.engine import Connection, Engine
from sqlalchemy.exc import IntegrityError
from sqlalchemy.pool import StaticPool

from kinematics import Manipulator

from .analysis import ALGORITHM_VERSION, Analysis, analysis_key
from .answers import Summary

__all__ = [
    "DEFAULT_DATABASE_URL", "DEFAULT_LOCK_TIMEOUT_SECONDS", "AnalysisInfo", "AnalysisStore", "CorruptAnalysisError",
    "create_tables", "make_engine", "write_transaction",
]

log = logging.getLogger(__name__)

DEFAULT_DATABASE_URL = "sqlite:///./assembly_modes.db"

# How long a statement waits for another process's lock before it fails
# (SQLite's busy timeout, PostgreSQL's lock_timeout).  A write here is short
# (a row update, or one blob insert), so this is ample.
DEFAULT_LOCK_TIMEOUT_SECONDS = 30.0
# Execution option that makes the next SQLite transaction BEGIN IMMEDIATE.
_IMMEDIATE = "assembly_modes_begin_immediate"
# Serialises CREATE TABLE across PostgreSQL processes starting together
# (concurrent CREATE TABLE IF NOT EXISTS can still collide on pg_type).
_DDL_LOCK_ID = 0x61736D6F  # "asmo"
# How often a connection that could not switch a new database to WAL tries again.
_WAL_RETRY_SECONDS = 0.01

metadata = sa.MetaData()

analyses = sa.Table(
    "analyses",
    metadata,
    sa.Column("key", sa.String(64), primary_key=True),
    sa.Column("name", sa.String(200), nullable=True),
    sa.Column("geometry", sa.JSON, nullable=False),
    sa.Column("depth", sa.Integer, nullable=False),
    sa.Column("algorithm_version", sa.String(64), nullable=False),
    sa.Column("summary", sa.JSON, nullable=False),
    sa.Column("blob", sa.LargeBinary, nullable=False),
    sa.Column("checksum", sa.String(64), nullable=False),
    sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
)


class CorruptAnalysisError(Exception):
    """A stored analysis could not be read back; its row has been deleted.

    Attributes
    ----------
    key : str
    reason : str
    """

    def __init__(self, key: str, reason: str):
        super().__init__(f"stored analysis {key} is corrupt ({reason}); it was deleted")
        self.key = key
        self.reason = reason


@dataclass(frozen=True)
class AnalysisInfo:
    """A stored analysis without its arrays."""

    key: str
    name: str | None
    geometry: dict[str, Any]
    depth: int
    algorithm_version: str
    summary: Summary
    checksum: str
    size_bytes: int
    created_at: datetime


def _is_sqlite(engine: Engine) -> bool:
    return engine.dialect.name == "sqlite"


def make_engine(url: str = DEFAULT_DATABASE_URL, *, lock_timeout: float = DEFAULT_LOCK_TIMEOUT_SECONDS,
                **kwargs) -> Engine:
    """An engine for ``url`` that is safe to share between processes.

    SQLite gets WAL, a busy timeout, foreign keys and explicit transaction
    control (pysqlite's own implicit BEGIN is turned off so that
    :func:`write_transaction` can issue ``BEGIN IMMEDIATE``).  On every
    backend a statement waits at most ``lock_timeout`` seconds for a lock
    held by another connection, then raises ``OperationalError``: the
    service answers 503 instead of hanging on a stuck lock holder.
    """
    if not lock_timeout > 0:
        raise ValueError("lock_timeout must be positive")
    timeout_ms = max(1, round(lock_timeout * 1000))
    sa_url = sa.make_url(url)
    if sa_url.get_backend_name() != "sqlite":
        kwargs.setdefault("pool_pre_ping", True)
        engine = sa.create_engine(sa_url, **kwargs)
        if sa_url.get_backend_name() == "postgresql":
            @event.listens_for(engine, "connect")
            def _lock_timeout(dbapi_connection, _record):
                # Outside a transaction, so that SQLAlchemy's own BEGIN follows.
                autocommit = dbapi_connection.autocommit
                dbapi_connection.autocommit = True
                with dbapi_connection.cursor() as cursor:
                    cursor.execute(f"SET lock_timeout = {timeout_ms}")
                dbapi_connection.autocommit = autocommit
        return engine
    if sa_url.database in (None, "", ":memory:"):
        # One shared connection, or every pooled connection would see its
        # own empty in-memory database.
        kwargs.setdefault("poolclass", StaticPool)
        kwargs.setdefault("connect_args", {"check_same_thread": False})
    engine = sa.create_engine(sa_url, **kwargs)

    @event.listens_for(engine, "connect")
    def _configure(dbapi_connection, _record):
        dbapi_connection.isolation_level = None
        cursor = dbapi_connection.cursor()
        cursor.execute(f"PRAGMA busy_timeout = {timeout_ms}")
        _switch_to_wal(cursor, lock_timeout)
        cursor.execute("PRAGMA synchronous = NORMAL")  # durable enough with WAL
        cursor.execute("PRAGMA foreign_keys = ON")
        cursor.close()

    @event.listens_for(engine, "begin")
    def _begin(connection):
        immediate = connection.get_execution_options().get(_IMMEDIATE, False)
        connection.exec_driver_sql("BEGIN IMMEDIATE" if immediate else "BEGIN")

    return engine


def _switch_to_wal(cursor, lock_timeout: float) -> None:
    """``PRAGMA journal_mode = WAL``, waiting up to ``lock_timeout`` seconds for a lock as other statements do.

    SQLite answers "database is locked" at once, without its busy handler,
    when another connection holds the write lock of a database not yet in
    WAL: a new database whose first writer is creating its tables while a
    second process opens it (two test workers, or the API and its worker,
    starting on one fresh file).
    """
    deadline = time.monotonic() + lock_timeout
    while True:
        try:
            cursor.execute("PRAGMA journal_mode = WAL")
            return
        except sqlite3.OperationalError as error:
            if "locked" not in str(error) or time.monotonic() >= deadline:
                raise
            time.sleep(_WAL_RETRY_SECONDS)


@contextlib.contextmanager
def write_transaction(engine: Engine) -> Iterator[Connection]:
    """A transaction that holds the write lock from its first statement.

    ``BEGIN IMMEDIATE`` on SQLite; an ordinary transaction elsewhere (row
    locks there come from the statements themselves, e.g. FOR UPDATE).
    """
    with engine.connect() as connection:
        if _is_sqlite(engine):
            connection = connection.execution_options(**{_IMMEDIATE: True})
        with connection.begin():
            yield connection


def create_tables(engine: Engine, table_metadata: sa.MetaData) -> None:
    """Create missing tables and missing nullable columns, safely when several
    processes start at once.

    Adding a nullable column is the one schema change made in place: a
    database written by an older release keeps working (its rows read the
    new column as NULL) instead of failing every query that names it.
    """
    with write_transaction(engine) as connection:
        if engine.dialect.name == "postgresql":
            connection.execute(sa.text("SELECT pg_advisory_xact_lock(:id)"), {"id": _DDL_LOCK_ID})
        table_metadata.create_all(connection, checkfirst=True)
        inspector = sa.inspect(connection)
        quote = engine.dialect.identifier_preparer.quote
        for table in table_metadata.sorted_tables:
            present = {column["name"] for column in inspector.get_columns(table.name)}
            for column in table.columns:
                if column.name in present:
                    continue
                if not column.nullable:
                    raise RuntimeError(f"table {table.name} lacks the non-nullable column {column.name}: "
                                       "migrate the database by hand")
                connection.exec_driver_sql(f"ALTER TABLE {quote(table.name)} ADD COLUMN {quote(column.name)} "
                                           f"{column.type.compile(dialect=engine.dialect)}")


def _encode(arrays: dict[str, np.ndarray]) -> bytes:
    for name, array in arrays.items():
        if np.asarray(array).dtype.kind not in "biuf":
            raise TypeError(f"array {name!r} is not plain numeric (dtype {np.asarray(array).dtype})")
    buffer = io.BytesIO()
    np.savez_compressed(buffer, allow_pickle=False, **arrays)
    return buffer.getvalue()


def _decode(blob: bytes) -> dict[str, np.ndarray]:
    with np.load(io.BytesIO(blob), allow_pickle=False) as archive:
        return {name: archive[name] for name in archive.files}


# What a damaged or foreign blob can raise while being unzipped and parsed.
_DECODE_ERRORS = (ValueError, OSError, EOFError, KeyError, zipfile.BadZipFile, zlib.error)
# What Analysis.from_arrays can raise on arrays that do not fit together.
_REBUILD_ERRORS = (ValueError, KeyError, IndexError, TypeError)


class AnalysisStore:
    """Analyses keyed by :func:`octree_store.analysis.analysis_key`.

    Parameters
    ----------
    url : str
        SQLAlchemy database URL; SQLite by default.
    engine : Engine, optional
        An existing engine (from :func:`make_engine`) to share.
    """

    def __init__(self, url: str = DEFAULT_DATABASE_URL, *, engine: Engine | None = None):
        self.engine = engine if engine is not None else make_engine(url)
        create_tables(self.engine, metadata)

    def save(self, analysis: Analysis, name: str | None = None) -> str:
        """Store ``analysis`` under its key and return the key.

        Saving a key that is already stored replaces its row; two processes
        saving the same key at once both succeed and one row remains (the
        key is a content hash, so both rows hold the same analysis).
        """
        key = analysis.key
        blob = _encode(analysis.to_arrays())
        values = {
            "name": name,
            "geometry": analysis.geometry.to_dict(),
            "depth": int(analysis.depth),
            "algorithm_version": ALGORITHM_VERSION,
            "summary": analysis.built_summary.to_dict(),
            "blob": blob,
            "checksum": hashlib.sha256(blob).hexdigest(),
            "created_at": datetime.now(UTC),
        }
        try:
            with write_transaction(self.engine) as connection:
                stored = connection.execute(
                    sa.select(analyses.c.name).where(analyses.c.key == key)).first()
                if stored is None:
                    connection.execute(analyses.insert().values(key=key, **values))
                else:
                    values["name"] = name or stored.name
                    connection.execute(analyses.update().where(analyses.c.key == key).values(**values))
        except IntegrityError:
            # Another process inserted the same key between our SELECT and
            # INSERT (possible on PostgreSQL): its row is just as good.
            log.info("analysis %s was saved concurrently by another process", key)
        return key

    def load(self, key: str) -> Analysis | None:
        """The stored analysis, or ``None`` when ``key`` is not stored.

        Raises
        ------
        CorruptAnalysisError
            The row was unreadable; it has been deleted.
        """
        with self.engine.connect() as connection:
            row = connection.execute(sa.select(analyses).where(analyses.c.key == key)).first()
        if row is None:
            return None
        if hashlib.sha256(row.blob).hexdigest() != row.checksum:
            self._discard(key, "checksum mismatch")
        try:
            arrays = _decode(row.blob)
        except _DECODE_ERRORS as error:
            self._discard(key, f"undecodable blob: {error}")
        try:
            geometry = Manipulator.from_dict(row.geometry)
        except (ValueError, TypeError) as error:
            self._discard(key, f"invalid geometry: {error}")
        if analysis_key(geometry, row.depth) != key:
            self._discard(key, "metadata does not match the key")
        try:
            return Analysis.from_arrays(geometry, row.depth, Summary.from_dict(row.summary), arrays)
        except _REBUILD_ERRORS as error:
            self._discard(key, f"arrays rejected: {error}")

    def _discard(self, key: str, reason: str) -> NoReturn:
        log.warning("deleting corrupt analysis %s: %s", key, reason)
        self.delete(key)
        raise CorruptAnalysisError(key, reason)

    def delete(self, key: str) -> bool:
        """Remove a stored analysis; whether there was one."""
        with write_transaction(self.engine) as connection:
            return connection.execute(analyses.delete().where(analyses.c.key == key)).rowcount > 0

    def exists(self, key: str) -> bool:
        """Whether ``key`` is stored (its blob is not checked)."""
        with self.engine.connect() as connection:
            return connection.execute(
                sa.select(analyses.c.key).where(analyses.c.key == key)).first() is not None

    def _infos(self, where=None) -> list[AnalysisInfo]:
        query = sa.select(
            analyses.c.key, analyses.c.name, analyses.c.geometry, analyses.c.depth,
            analyses.c.algorithm_version, analyses.c.summary, analyses.c.checksum,
            sa.func.length(analyses.c.blob).label("size_bytes"), analyses.c.created_at,
        ).order_by(analyses.c.created_at, analyses.c.key)
        if where is not None:
            query = query.where(where)
        with self.engine.connect() as connection:
            rows = [row._asdict() for row in connection.execute(query)]
        return [AnalysisInfo(**{**row, "summary": Summary.from_dict(row["summary"])}) for row in rows]

    def info(self, key: str) -> AnalysisInfo | None:
        """Metadata and summary of one stored analysis, without its arrays."""
        found = self._infos(analyses.c.key == key)
        return found[0] if found else None

    def summaries(self, keys) -> dict[str, Summary]:
        """The summaries of the stored analyses among ``keys``."""
        keys = list(keys)
        if not keys:
            return {}
        query = sa.select(analyses.c.key, analyses.c.summary).where(analyses.c.key.in_(keys))
        with self.engine.connect() as connection:
            rows = connection.execute(query).all()
        return {key: Summary.from_dict(summary) for key, summary in rows}

    def list(self) -> list[AnalysisInfo]:
        """Every stored analysis, oldest first, without arrays."""
        return self._infos()
