"""The analysis store: exact round trips, corruption detection, both databases."""
from __future__ import annotations

import contextlib
import sqlite3
import threading
import time
import uuid

import numpy as np
import pytest
import sqlalchemy as sa

from octree_store.store import AnalysisStore, CorruptAnalysisError, analyses

POSTGRES = "postgresql+psycopg://postgres@127.0.0.1:5432/test"


@contextlib.contextmanager
def _postgres_schema():
    """A PostgreSQL URL whose connections see only a fresh schema."""
    admin = sa.create_engine(POSTGRES)
    schema = f"store_{uuid.uuid4().hex[:12]}"
    try:
        with admin.begin() as connection:
            connection.exec_driver_sql(f"CREATE SCHEMA {schema}")
    except sa.exc.OperationalError as error:
        admin.dispose()
        pytest.skip(f"PostgreSQL unreachable: {error}")
    try:
        yield f"{POSTGRES}?options=-csearch_path%3D{schema}"
    finally:
        with admin.begin() as connection:
            connection.exec_driver_sql(f"DROP SCHEMA {schema} CASCADE")
        admin.dispose()


@pytest.fixture(params=["sqlite", "postgresql"])
def store(request, tmp_path):
    if request.param == "sqlite":
        store = AnalysisStore(f"sqlite:///{tmp_path / 'store.db'}")
        yield store
        store.engine.dispose()
    else:
        with _postgres_schema() as url:
            store = AnalysisStore(url)
            yield store
            store.engine.dispose()


def _assert_same_arrays(expected, actual):
    assert set(expected) == set(actual)
    for name, array in expected.items():
        array = np.asarray(array)
        assert actual[name].dtype == array.dtype, name
        assert actual[name].shape == array.shape, name
        assert actual[name].tobytes() == array.tobytes(), name


def test_round_trip_is_bit_exact(store, seed_analysis_depth5):
    key = store.save(seed_analysis_depth5, name="seed")
    assert key == seed_analysis_depth5.key
    assert store.exists(key)
    started = time.perf_counter()
    loaded = store.load(key)
    print(f"\nreload of a depth-5 analysis ({store.engine.dialect.name}): "
          f"{(time.perf_counter() - started) * 1e3:.1f} ms, {store.info(key).size_bytes} bytes")
    _assert_same_arrays(seed_analysis_depth5.to_arrays(), loaded.to_arrays())
    assert loaded.summary == seed_analysis_depth5.summary
    assert loaded.depth == seed_analysis_depth5.depth
    assert loaded.geometry == seed_analysis_depth5.geometry
    # The loaded analysis answers queries exactly like the built one.
    poses = np.array([[10.0, 12.0, 0.5], [5.0, 15.0, -2.0], [100.0, 0.0, 0.0]])
    assert loaded.classify(poses) == seed_analysis_depth5.classify(poses)


def test_info_list_and_missing(store, seed_analysis_depth5):
    assert store.load("0" * 64) is None
    assert not store.exists("0" * 64)
    assert store.list() == []
    store.save(seed_analysis_depth5, name="seed")
    (info,) = store.list()
    assert info.key == seed_analysis_depth5.key and info.name == "seed" and info.depth == 5
    assert info.summary == seed_analysis_depth5.summary
    assert info.size_bytes > 0 and len(info.checksum) == 64
    assert store.summaries([info.key, "x"]) == {info.key: seed_analysis_depth5.summary}
    # Saving again replaces the row (keeping its name) instead of failing.
    store.save(seed_analysis_depth5)
    assert [i.name for i in store.list()] == ["seed"]


def test_a_row_written_before_the_checks_and_safe_regions_still_loads(store, seed_analysis_depth5):
    """Rows of the same algorithm version written before ``verified``, ``checks``, ``safe_regions`` and
    ``gluing.contested_cells`` existed read back with their defaults: unverified, none of them."""
    key = store.save(seed_analysis_depth5)
    old = {name: value for name, value in seed_analysis_depth5.summary.to_dict().items()
           if name not in ("verified", "checks", "safe_regions")}
    old["gluing"] = {name: value for name, value in old["gluing"].items() if name != "contested_cells"}
    _tamper(store, key, summary=old)
    summary = store.load(key).summary
    assert summary.verified is False and summary.checks == () and summary.safe_regions == ()
    assert summary.gluing.contested_cells == 0 and summary.aspects == seed_analysis_depth5.summary.aspects
    assert store.summaries([key]) == {key: summary} and store.info(key).summary == summary


def _tamper(store, key, **values):
    with store.engine.begin() as connection:
        connection.execute(analyses.update().where(analyses.c.key == key).values(**values))


def _blob(store, key) -> bytes:
    with store.engine.connect() as connection:
        return connection.execute(sa.select(analyses.c.blob).where(analyses.c.key == key)).scalar_one()


def test_flipped_byte_fails_the_checksum(store, seed_analysis_depth5):
    key = store.save(seed_analysis_depth5)
    blob = bytearray(_blob(store, key))
    blob[len(blob) // 2] ^= 0xFF
    _tamper(store, key, blob=bytes(blob))
    with pytest.raises(CorruptAnalysisError, match="checksum"):
        store.load(key)
    # The row was deleted, so the next load is a plain miss: rebuild.
    assert not store.exists(key)
    assert store.load(key) is None


def test_undecodable_blob_with_valid_checksum(store, seed_analysis_depth5):
    import hashlib

    key = store.save(seed_analysis_depth5)
    garbage = b"not an npz archive at all"
    _tamper(store, key, blob=garbage, checksum=hashlib.sha256(garbage).hexdigest())
    with pytest.raises(CorruptAnalysisError, match="undecodable"):
        store.load(key)
    assert not store.exists(key)


def test_pickled_arrays_are_refused(store, seed_analysis_depth5):
    """An object array in a blob (which would need pickle) is corruption, never code."""
    import hashlib
    import io

    key = store.save(seed_analysis_depth5)
    buffer = io.BytesIO()
    np.savez_compressed(buffer, payload=np.array([{"x": 1}], dtype=object))
    blob = buffer.getvalue()
    _tamper(store, key, blob=blob, checksum=hashlib.sha256(blob).hexdigest())
    with pytest.raises(CorruptAnalysisError):
        store.load(key)


def test_metadata_must_match_the_key(store, seed_analysis_depth5):
    key = store.save(seed_analysis_depth5)
    _tamper(store, key, depth=6)
    with pytest.raises(CorruptAnalysisError, match="key"):
        store.load(key)


def test_object_arrays_are_not_saved(store, seed_analysis_depth5):
    class Bad:
        geometry, depth, summary, key = seed_analysis_depth5.geometry, 5, {}, seed_analysis_depth5.key

        def to_arrays(self):
            return {"x": np.array([object()])}

    with pytest.raises(TypeError, match="numeric"):
        store.save(Bad())


@pytest.mark.parametrize("backend", ["sqlite", "postgresql"])
def test_lock_timeout_is_set_on_every_connection(backend, tmp_path):
    from octree_store.store import make_engine

    with contextlib.ExitStack() as stack:
        url = (f"sqlite:///{tmp_path / 'lock.db'}" if backend == "sqlite"
               else stack.enter_context(_postgres_schema()))
        engine = make_engine(url, lock_timeout=1.25)
        query = "PRAGMA busy_timeout" if backend == "sqlite" else "SHOW lock_timeout"
        with engine.connect() as connection:
            value = connection.exec_driver_sql(query).scalar()
        engine.dispose()
    # SQLite reports milliseconds; PostgreSQL its own rendering of 1250 ms.
    assert str(value) in ("1250", "1250ms")


def test_a_new_database_locked_by_its_first_writer_is_waited_for(tmp_path):
    """Another connection writes to a database not yet in WAL (a first process creating its tables):
    SQLite refuses the switch to WAL at once, without its busy handler, so the engine waits as for any lock
    (it used to raise "database is locked", seen with two test workers opening one fresh store)."""
    from octree_store.store import make_engine

    path = tmp_path / "fresh.db"
    holding, release = threading.Event(), threading.Event()

    def first_writer():
        connection = sqlite3.connect(path, isolation_level=None)
        connection.execute("CREATE TABLE t (x)")
        connection.execute("BEGIN IMMEDIATE")
        connection.execute("INSERT INTO t VALUES (1)")
        holding.set()
        release.wait(10)
        connection.execute("COMMIT")
        connection.close()

    writer = threading.Thread(target=first_writer)
    writer.start()
    assert holding.wait(10)
    threading.Timer(0.3, release.set).start()
    engine = make_engine(f"sqlite:///{path}", lock_timeout=10)
    started = time.monotonic()
    with engine.connect() as connection:
        mode = connection.exec_driver_sql("PRAGMA journal_mode").scalar()
    waited = time.monotonic() - started
    writer.join()
    engine.dispose()
    assert mode == "wal"
    assert waited >= 0.2


def test_a_lock_held_past_the_timeout_still_fails(tmp_path):
    from octree_store.store import make_engine

    path = tmp_path / "held.db"
    holder = sqlite3.connect(path, isolation_level=None)
    holder.execute("CREATE TABLE t (x)")
    holder.execute("BEGIN IMMEDIATE")
    engine = make_engine(f"sqlite:///{path}", lock_timeout=0.2)
    with pytest.raises(sa.exc.OperationalError, match="locked"):
        engine.connect()
    holder.execute("ROLLBACK")
    holder.close()
    engine.dispose()


@pytest.mark.parametrize("seconds", [0, -1.0, float("nan")])
def test_lock_timeout_must_be_positive(seconds):
    from octree_store.store import make_engine

    with pytest.raises(ValueError, match="lock_timeout"):
        make_engine("sqlite://", lock_timeout=seconds)
