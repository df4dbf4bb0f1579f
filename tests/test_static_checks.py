"""Static checks over the packages' source: no pickle, SQL only through the ORM, imports one way.

Read with ``ast``, so a comment or a docstring that mentions a name is not a
hit, and an aliased import is.
"""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("kinematics", "octree_store", "service")
UNSAFE_MODULES = {"pickle", "cPickle", "_pickle", "dill", "cloudpickle", "shelve", "marshal", "joblib"}

# Every SQL string the packages send past SQLAlchemy's expression language,
# with why it cannot go through it.  Values are only ever integers computed
# by the code itself, never request data.
RAW_SQL_ALLOWED = {
    ("octree_store/store.py", 'f"SET lock_timeout = {timeout_ms}"'):
        "a session setting at connect time (PostgreSQL); timeout_ms is an int from the settings",
    ("octree_store/store.py", 'f"PRAGMA busy_timeout = {timeout_ms}"'):
        "SQLite connection setup; timeout_ms is an int from the settings",
    ("octree_store/store.py", '"PRAGMA journal_mode = WAL"'): "SQLite connection setup",
    ("octree_store/store.py", '"PRAGMA synchronous = NORMAL"'): "SQLite connection setup",
    ("octree_store/store.py", '"PRAGMA foreign_keys = ON"'): "SQLite connection setup",
    ("octree_store/store.py", '"BEGIN IMMEDIATE" if immediate else "BEGIN"'):
        "transaction control: SQLAlchemy has no BEGIN IMMEDIATE for pysqlite",
    ("octree_store/store.py", '"SELECT pg_advisory_xact_lock(:id)"'):
        "an advisory lock has no ORM form; the id is a bound parameter",
    ("octree_store/store.py", 'f"ALTER TABLE {quote(table.name)} ADD COLUMN {quote(column.name)} "\n'
                              '                                           f"{column.type.compile(dialect=engine.dialect)}"'):
        "adding a nullable column to an existing table; names are the ORM's own, quoted by the dialect",
}


def _sources():
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            yield path.relative_to(ROOT).as_posix(), path.read_text()


SOURCES = dict(_sources())


def _calls(tree):
    for node in ast.walk(tree):
        if isinstance(node, ast.Call):
            func = node.func
            name = func.attr if isinstance(func, ast.Attribute) else func.id if isinstance(func, ast.Name) else None
            yield name, node


def test_the_packages_were_read():
    assert {"service/app.py", "octree_store/store.py", "kinematics/forward.py"} <= set(SOURCES)


@pytest.mark.parametrize("path", sorted(SOURCES))
def test_no_pickle(path):
    tree = ast.parse(SOURCES[path])
    imported = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            imported |= {alias.name.split(".")[0] for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            imported.add(node.module.split(".")[0])
    assert not imported & UNSAFE_MODULES, imported & UNSAFE_MODULES
    for name, call in _calls(tree):
        keywords = {keyword.arg: keyword.value for keyword in call.keywords}
        if "allow_pickle" in keywords:
            assert isinstance(keywords["allow_pickle"], ast.Constant) and keywords["allow_pickle"].value is False, \
                f"{path}:{call.lineno} allows pickle"
        receiver = getattr(call.func, "value", None)
        if name == "load" and isinstance(receiver, ast.Name) and receiver.id in ("np", "numpy"):
            # numpy.load accepts pickles unless told not to: say so at each call.
            assert "allow_pickle" in keywords, f"{path}:{call.lineno}: load() without allow_pickle=False"


def _raw_sql(path: str) -> list[str]:
    """Source of each SQL string handed to a driver or to ``text()`` in ``path``."""
    source = SOURCES[path]
    found = []
    for name, call in _calls(ast.parse(source)):
        # text() is SQLAlchemy's only when called bare or on sa/sqlalchemy:
        # matplotlib's figure.text() and ax.text() draw labels.
        receiver = getattr(call.func, "value", None)
        sql_text = name == "text" and (isinstance(call.func, ast.Name) or (
            isinstance(receiver, ast.Name) and receiver.id in ("sa", "sqlalchemy")))
        if sql_text or name == "exec_driver_sql" or name == "execute" and call.args and isinstance(
                call.args[0], (ast.Constant, ast.JoinedStr, ast.IfExp, ast.BinOp)):
            found.append(ast.get_source_segment(source, call.args[0]))
    return found


def test_sql_goes_through_the_orm_except_where_justified():
    found = {(path, segment) for path in SOURCES for segment in _raw_sql(path)}
    assert found == set(RAW_SQL_ALLOWED), {
        "unexpected": sorted(found - set(RAW_SQL_ALLOWED)), "gone": sorted(set(RAW_SQL_ALLOWED) - found)}


def test_the_raw_sql_detector_sees_what_it_should():
    SOURCES["service/_probe.py"] = ('import sqlalchemy as sa\n'
                                    'def f(connection, name):\n'
                                    '    connection.execute(sa.text(f"DELETE FROM jobs WHERE name = \'{name}\'"))\n'
                                    '    connection.exec_driver_sql("VACUUM")\n'
                                    '    connection.execute(jobs.select())\n')
    try:
        assert set(_raw_sql("service/_probe.py")) == {'f"DELETE FROM jobs WHERE name = \'{name}\'"', '"VACUUM"'}
    finally:
        del SOURCES["service/_probe.py"]


# Each package may import only the packages below it: service -> octree_store -> kinematics.
LAYERS = {"kinematics": set(), "octree_store": {"kinematics"}, "service": {"kinematics", "octree_store"}}


def _imported_packages(tree):
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            yield from (alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            yield node.module.split(".")[0]


@pytest.mark.parametrize("path", sorted(SOURCES))
def test_imports_point_one_way(path):
    package = path.split("/")[0]
    upward = (set(_imported_packages(ast.parse(SOURCES[path]))) & set(LAYERS)) - LAYERS[package] - {package}
    assert not upward, f"{path} imports {sorted(upward)}, above {package}"
