"""``assembly-modes``: help, tables, and --json identical to the HTTP twin's body."""
from __future__ import annotations

import io
import json
import subprocess
import sys

import pytest
from fastapi.testclient import TestClient

from kinematics import SEED_NAME
from service.app import create_app
from service.cli import build_parser, main
from service.schemas import SEED_GEOMETRY

COMMANDS = ["serve", "worker", "ik", "fk", "analyze", "plan", "figures"]


@pytest.fixture
def environment(monkeypatch, sqlite_url):
    monkeypatch.setenv("ASSEMBLY_MODES_DATABASE_URL", sqlite_url)
    monkeypatch.setenv("ASSEMBLY_MODES_DEFAULT_DEPTH", "5")
    return sqlite_url


@pytest.fixture
def http(environment, make_settings):
    with TestClient(create_app(make_settings(environment))) as client:
        yield client


def run(capsys, *argv, stdin: str | None = None, monkeypatch=None):
    if stdin is not None:
        monkeypatch.setattr(sys, "stdin", io.StringIO(stdin))
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


@pytest.mark.parametrize("command", COMMANDS)
def test_every_command_has_help(capsys, command):
    with pytest.raises(SystemExit) as done:
        build_parser().parse_args([command, "--help"])
    assert done.value.code == 0
    assert f"assembly-modes {command}" in capsys.readouterr().out


def test_subcommands_are_exactly_these():
    subparsers = next(a for a in build_parser()._actions if a.dest == "command")
    assert sorted(subparsers.choices) == sorted(COMMANDS)


def test_module_entry_point():
    done = subprocess.run([sys.executable, "-m", "service.cli", "--help"], capture_output=True, text=True,
                          timeout=60)
    assert done.returncode == 0 and "ASSEMBLY_MODES_DATABASE_URL" in done.stdout


def test_ik_json_is_the_http_body(capsys, http):
    poses = [[10.0, 12.0, 0.5], [-3.0, 4.0, 3.1]]
    code, out, _ = run(capsys, "ik", "--poses", "10", "12", "0.5", "--poses", "-3", "4", "3.1", "--json")
    response = http.post("/v1/kinematics/inverse", json={"geometry": SEED_GEOMETRY, "poses": poses})
    assert code == 0 and out == response.text + "\n"


def test_fk_json_from_stdin_is_the_http_body(capsys, http, monkeypatch):
    joints = [[20.0, 22.0, 18.0], [12.0, 12.0, 12.0]]
    code, out, _ = run(capsys, "fk", "--joints-file", "-", "--json", stdin=json.dumps(joints),
                       monkeypatch=monkeypatch)
    response = http.post("/v1/kinematics/forward", json={"geometry": SEED_GEOMETRY, "joints": joints})
    assert code == 0 and out == response.text + "\n"


def test_readable_tables(capsys, environment, tmp_path):
    geometry = tmp_path / "geometry.json"
    geometry.write_text(json.dumps(SEED_GEOMETRY))
    code, out, _ = run(capsys, "ik", "--geometry", str(geometry), "--poses", "10", "12", "0.5")
    assert code == 0 and "rho1" in out and "15.6205" in out and "yes" in out
    code, out, _ = run(capsys, "fk", "--joints", "12", "12", "12", "--joints", "1", "1", "1")
    assert code == 0 and len(out.splitlines()) == 2 + 6 + 1 and "no real solution" in out  # header, modes, none


def test_invalid_input_exits_2_with_the_http_error_body(capsys, http, tmp_path):
    bad = {**SEED_GEOMETRY, "base": [[0, 0], [1, 1], [2, 2]]}
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(bad))
    code, out, _ = run(capsys, "ik", "--geometry", str(path), "--poses", "1", "2", "3", "--json")
    response = http.post("/v1/kinematics/inverse", json={"geometry": bad, "poses": [[1, 2, 3]]})
    assert code == 2 and json.loads(out) == response.json()
    code, _, err = run(capsys, "ik", "--geometry", str(path), "--poses", "1", "2", "3")
    assert code == 2 and "body.geometry.base: base points are collinear" in err
    code, _, err = run(capsys, "fk")
    assert code == 2 and "--joints" in err
    code, _, err = run(capsys, "ik", "--geometry", str(tmp_path / "missing.json"), "--poses", "1", "2", "3")
    assert code == 2 and "cannot read" in err


def test_analyze_builds_once_then_matches_get(capsys, environment, make_settings):
    code, out, err = run(capsys, "analyze")
    assert code == 0
    assert "100% ready" in err and "[" in err  # the progress bar, on stderr
    assert f"name:     {SEED_NAME}" in out and "status:   ready" in out
    code, out, err = run(capsys, "analyze", "--json")
    assert code == 0 and err == ""  # loaded from the cache: nothing to build
    with TestClient(create_app(make_settings(environment))) as http:
        response = http.get(f"/v1/manipulators/{SEED_NAME}")
    assert response.json()["status"] == "ready"
    assert out == response.text + "\n"


def test_analyze_rejects_a_depth_out_of_range(capsys, environment):
    code, _, err = run(capsys, "analyze", "--depth", "99")
    assert code == 2 and "body.depth" in err


def test_plan_json_is_the_http_body(capsys, environment, make_settings):
    start, goal = ["10", "12", "0.5"], ["10.2", "11.9", "0.52"]
    code, out, err = run(capsys, "plan", "--start", *start, "--goal", *goal, "--json")
    assert code == 0 and "ready" in err
    with TestClient(create_app(make_settings(environment))) as http:
        response = http.post(f"/v1/manipulators/{SEED_NAME}/plan",
                             json={"start": [float(v) for v in start], "goal": [float(v) for v in goal]})
    assert response.status_code == 200
    assert out == response.text + "\n"
    code, out, _ = run(capsys, "plan", "--start", *start, "--goal", "100", "0", "0")
    assert code == 0 and out.startswith("case 0:")
