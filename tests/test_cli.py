"""The ``ilcrf`` command line, driven through subprocesses as a user would."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest


def run_cli(*args: str, env: dict | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "ilcrf_pyro", *args], capture_output=True,
                          text=True, timeout=300, env={**os.environ, **(env or {})})


def test_demo_writes_summary_and_figure(tmp_path):
    result = run_cli("demo", "--out", str(tmp_path), "--synthetic", "8", "--quiet")
    assert result.returncode == 0, result.stderr
    summary = json.loads((tmp_path / "summary.json").read_text())
    rows = {(r["source"], r["room_type"]): r for r in summary["table"]}
    assert rows[("synthetic", "all")]["scenes"] == 8
    assert rows[("ai2thor", "all")]["scenes"] == 195
    assert rows[("ai2thor", "kitchen")]["scenes"] == 30
    png = tmp_path / "rooms_top.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000
    assert "room_type" in result.stdout and "ai2thor" in result.stdout
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rooms_top.png", "summary.json"]


def test_help_for_every_command():
    assert "demo" in run_cli("--help").stdout
    assert "--out" in run_cli("demo", "--help").stdout


@pytest.mark.parametrize("args, env, fragment", [
    (["demo", "--synthetic", "0"], None, "positive integer"),
    (["demo", "--quiet"], {"ILCRF_THOR_METADATA": "/nonexistent/metadata.json"},
     "/nonexistent/metadata.json"),
])
def test_user_errors_are_one_line_without_traceback(tmp_path, args, env, fragment):
    result = run_cli(*args, "--out", str(tmp_path), env=env)
    assert result.returncode == 2
    assert fragment in result.stderr
    assert "Traceback" not in result.stderr
