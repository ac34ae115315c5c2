"""Where the data sets are, whether they are complete, and ``ilcrf data add cornell``."""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from _cornell_data import real_root

from ilcrf_pyro.data import cornell, sources
from ilcrf_pyro.data.cornell import ROOT_ENV_VAR, resolve_root
from ilcrf_pyro.data.sources import (
    CORNELL_FOLDER,
    DATA_DIR_ENV,
    add_cornell,
    check_cornell,
    cornell_manifest,
    data_sources,
    user_data_dir,
)

TINY = {"labels.txt": b"wall\nfloor\n", "home/data_nodefeats.txt": b"@DATA\n1\t1\t1\n",
        "office/labelmap.txt": b"1 1\n"}


@pytest.fixture
def tiny(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A three-file 'data set' and its manifest in place of the Cornell one."""
    root = tmp_path / "copy"
    for relative, data in TINY.items():
        (root / relative).parent.mkdir(parents=True, exist_ok=True)
        (root / relative).write_bytes(data)
    manifest = {relative: {"sha256": hashlib.sha256(data).hexdigest(), "bytes": len(data)}
                for relative, data in TINY.items()}
    monkeypatch.setattr(sources, "cornell_manifest", lambda: manifest)
    monkeypatch.delenv(ROOT_ENV_VAR, raising=False)
    monkeypatch.setenv(DATA_DIR_ENV, str(tmp_path / "user"))
    return root


def test_the_manifest_lists_the_published_files():
    manifest = cornell_manifest()
    assert len(manifest) == 39 and "labels.txt" in manifest
    assert {"home/data_nodefeats.txt", "office/data_nodefeats.txt",
            "home/svmstruct/fold1.test"} <= set(manifest)
    assert all(len(entry["sha256"]) == 64 and entry["bytes"] > 0 for entry in manifest.values())


@pytest.mark.cornell
def test_the_real_copy_is_complete():
    check = check_cornell(real_root())
    assert check.complete, check.describe()
    assert check.describe() == "complete (39 files, sha256 checked)"


def test_missing_and_changed_files_are_named(tiny: Path, tmp_path: Path):
    assert check_cornell(tiny).complete
    (tiny / "office/labelmap.txt").unlink()
    (tiny / "labels.txt").write_bytes(b"wall\nfloor\nsofa\n")
    check = check_cornell(tiny)
    assert (check.missing, check.changed) == (["office/labelmap.txt"], ["labels.txt"])
    assert check.describe() == ("incomplete: 1 missing (first: office/labelmap.txt); 1 differ "
                                "from the published files (first: labels.txt)")
    same_size = tiny / "home/data_nodefeats.txt"
    same_size.write_bytes(same_size.read_bytes().replace(b"1\t1\t1", b"1\t1\t2"))
    assert "home/data_nodefeats.txt" in check_cornell(tiny).changed  # the checksum catches it
    assert check_cornell(tmp_path / "nowhere").describe() == "not found"


def test_add_verifies_copies_and_replaces_atomically(tiny: Path, tmp_path: Path):
    target = add_cornell(tiny)
    assert target == user_data_dir() / CORNELL_FOLDER == tmp_path / "user" / CORNELL_FOLDER
    assert check_cornell(target).complete
    assert resolve_root() == target  # load_cornell's default now finds it
    assert add_cornell(tiny) == target and check_cornell(target).complete  # again: replaced
    assert sorted(p.name for p in target.parent.iterdir()) == [CORNELL_FOLDER]  # no temp left
    (tiny / "labels.txt").write_bytes(b"changed\n")
    with pytest.raises(ValueError, match=r"labels\.txt.*nothing was copied"):
        add_cornell(tiny)
    assert check_cornell(target).complete  # the previous copy is untouched
    assert sorted(p.name for p in target.parent.iterdir()) == [CORNELL_FOLDER]


def test_failed_move_keeps_the_previous_copy(tiny: Path, monkeypatch: pytest.MonkeyPatch):
    target = add_cornell(tiny)
    real_replace = os.replace

    def failing(src, dst):
        if Path(dst) == target and ".cornell_rgbd.old." not in str(src):
            raise OSError("disk full")
        return real_replace(src, dst)

    monkeypatch.setattr(sources.os, "replace", failing)
    with pytest.raises(OSError, match="disk full"):
        add_cornell(tiny)
    assert check_cornell(target).complete
    assert sorted(p.name for p in target.parent.iterdir()) == [CORNELL_FOLDER]


def test_where_load_cornell_looks(tiny: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    monkeypatch.setattr(cornell, "default_root", lambda: tmp_path / "beside")
    with pytest.raises(FileNotFoundError) as error:
        resolve_root()
    message = str(error.value)
    assert f"{tmp_path / 'user' / CORNELL_FOLDER} (from the user data folder)" in message
    assert f"{tmp_path / 'beside'} (from the default location)" in message
    assert "ilcrf data add cornell PATH" in message
    (tmp_path / "beside").mkdir()
    assert resolve_root() == tmp_path / "beside"
    added = add_cornell(tiny)
    assert resolve_root() == added  # the user's copy comes first
    monkeypatch.setenv(ROOT_ENV_VAR, str(tmp_path / "explicit"))  # set: it alone counts
    with pytest.raises(FileNotFoundError, match=r"explicit \(from \$ILCRF_CORNELL_ROOT\)"):
        resolve_root()
    rows = {row["name"]: row for row in data_sources()}
    assert rows["cornell"]["path"] is None and "not found" in rows["cornell"]["status"]
    monkeypatch.setenv(ROOT_ENV_VAR, str(tiny))
    rows = {row["name"]: row for row in data_sources()}
    assert rows["cornell"]["status"] == "complete (3 files, sha256 checked)"
    assert rows["cornell"]["source"] == f"${ROOT_ENV_VAR}"
    assert rows["ai2thor"]["status"].startswith("present")
    assert rows["synthetic"]["status"] == "always available"


def _cli(*args: str, env: dict) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "ilcrf_pyro", *args], capture_output=True,
                          text=True, env={**os.environ, **env}, timeout=300)


def test_cli_lists_and_refuses_a_bad_copy(tmp_path: Path):
    env = {DATA_DIR_ENV: str(tmp_path / "user"), ROOT_ENV_VAR: str(tmp_path / "nowhere")}
    done = _cli("data", "--json", env=env)
    assert done.returncode == 0, done.stderr
    rows = {row["name"]: row for row in json.loads(done.stdout)}
    assert set(rows) == {"cornell", "ai2thor", "synthetic"}
    assert "not found" in rows["cornell"]["status"]
    (tmp_path / "bad").mkdir()
    done = _cli("data", "add", "cornell", str(tmp_path / "bad"), env=env)
    assert done.returncode == 2
    assert done.stderr.count("\n") == 1 and "39 missing" in done.stderr
    assert not (tmp_path / "user").exists()
    done = _cli("data", "add", env=env)
    assert done.returncode == 2 and "give the data set and its folder" in done.stderr


@pytest.mark.cornell
def test_cli_adds_the_real_copy(tmp_path: Path):
    env = {DATA_DIR_ENV: str(tmp_path / "user")}
    clean = {k: v for k, v in os.environ.items() if k != ROOT_ENV_VAR}
    done = subprocess.run([sys.executable, "-m", "ilcrf_pyro", "data", "add", "cornell",
                           str(real_root())], capture_output=True, text=True,
                          env={**clean, **env}, timeout=300)
    assert done.returncode == 0, done.stderr
    target = tmp_path / "user" / CORNELL_FOLDER
    assert check_cornell(target).complete
    done = subprocess.run([sys.executable, "-m", "ilcrf_pyro", "data"], capture_output=True,
                          text=True, env={**clean, **env}, timeout=300)
    assert f"cornell at {target} (the user data folder): complete" in done.stdout
