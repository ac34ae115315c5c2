"""Table 2's tasks on ``dask.distributed``: the same tables serially and on workers,
resumed runs, failed tasks (experiments/labeling.py, cornell_cv, thor_labeling_cv)."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import pytest

from ilcrf_pyro.data.cornell import load_cornell
from ilcrf_pyro.data.thor import main_thor_rooms
from ilcrf_pyro.labeling import cornell_evaluation, thor_evaluation

EXPERIMENTS = Path(__file__).resolve().parents[1] / "experiments"
#: A THOR configuration smaller than QUICK (6 rooms, 2 labeler passes): a few seconds.
TINY_THOR = {**thor_evaluation.QUICK, "num_rooms": 6, "max_epochs": 2}
RUN_TIMES = {"seconds", "timings"}


def _without_run_times(value):
    """``value`` less its wall-time entries (the only part that may differ between runs)."""
    if isinstance(value, dict):
        return {k: _without_run_times(v) for k, v in value.items() if k not in RUN_TIMES}
    if isinstance(value, list):
        return [_without_run_times(v) for v in value]
    return value


def _script(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(EXPERIMENTS / "labeling.py"), *args],
                          capture_output=True, text=True, cwd=cwd, timeout=600)


def _labeling_script():
    spec = importlib.util.spec_from_file_location("labeling_script",
                                                  EXPERIMENTS / "labeling.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def cluster():
    """A 2-worker ``LocalCluster``'s address, shared by this module's cluster checks."""
    from distributed import LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address=None) as local:
        yield local.scheduler_address


@pytest.mark.cornell
def test_cornell_script_gives_one_table_serially_on_two_workers_and_resumed(tmp_path):
    serial, workers = tmp_path / "serial", tmp_path / "workers"
    common = ("--dataset", "cornell", "--room", "office", "--quick")
    done = _script(*common, "--serial", "--out", str(serial), cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    done = _script(*common, "--workers", "2", "--out", str(workers), cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    names = ("table2.json", "cornell_office.json")
    expected = {n: _without_run_times(json.loads((serial / n).read_text())) for n in names}
    for name in names:
        assert _without_run_times(json.loads((workers / name).read_text())) == expected[name]
    assert expected["table2.json"]["office"]["node_only"]["micro"] > 0
    tasks = serial / "tasks" / "cornell_office"
    files = sorted(tasks.glob("room-office_*.json"))
    assert len(files) == 6  # 2 folds x majority, node_only, node_only_raw; no context
    removed, kept = files[0], files[1:]
    written = {path: path.stat().st_mtime_ns for path in kept}
    removed.unlink()
    done = _script(*common, "--serial", "--resume", "--out", str(serial), cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert removed.is_file()  # rerun
    assert {path: path.stat().st_mtime_ns for path in kept} == written  # loaded, not rerun
    for name in names:
        assert _without_run_times(json.loads((serial / name).read_text())) == expected[name]
    done = _script("--dataset", "cornell", "--room", "office", "--serial", "--resume",
                   "--out", str(serial), cwd=tmp_path)  # not --quick: other settings
    assert done.returncode == 2 and "holds results of other settings" in done.stderr


@pytest.mark.cornell
def test_home_context_and_thor_folds_give_the_same_numbers_on_a_cluster(cluster, tmp_path):
    home = load_cornell("home")
    # one C and edge_C, no inner folds: the nested choice of C on two workers is the
    # office script test's above
    options = {"rows": ("context",), "epochs": cornell_evaluation.QUICK_EPOCHS,
               "folds": (0,), "C_grid": (10.0,), "edge_C_grid": (1.0,), "progress": False}
    serial = cornell_evaluation.cornell_cv(home, **options)
    remote = cornell_evaluation.cornell_cv(home, scheduler=cluster,
                                           results_dir=tmp_path / "home", **options)
    assert _without_run_times(remote) == _without_run_times(serial)
    assert serial["rows"]["context"]["micro"] > 0 and serial["failures"] == []

    rooms = main_thor_rooms()
    options = {"num_folds": 2, "settings": TINY_THOR, "progress": False}
    serial = thor_evaluation.thor_labeling_cv(rooms, **options)
    remote = thor_evaluation.thor_labeling_cv(rooms, scheduler=cluster,
                                              results_dir=tmp_path / "thor", **options)
    assert _without_run_times(remote) == _without_run_times(serial)
    assert len(list((tmp_path / "thor").glob("fold-*_seed-0_*.json"))) == 2
    assert set(serial["timings"]) >= {"graphs_s", "learning_s", "crf_ilcrf_s", "total_s"}


@pytest.mark.cornell
def test_a_failed_cornell_task_is_printed_listed_and_left_out(tmp_path, monkeypatch, caplog):
    script = _labeling_script()
    real = cornell_evaluation.evaluate_fold_row
    fold_1 = load_cornell("office").split(1)[1][0].scene  # fold 1's first test scene

    def flaky(row, room, train, test, *args, **kwargs):
        if row == "node_only" and test[0].scene == fold_1:
            raise RuntimeError("boom\nsecond line")
        return real(row, room, train, test, *args, **kwargs)

    monkeypatch.setattr(cornell_evaluation, "evaluate_fold_row", flaky)
    status = script.main(["--dataset", "cornell", "--room", "office", "--quick", "--serial",
                          "--out", str(tmp_path)])
    assert status == 1
    assert ("task failed: room=office fold_scheme=contiguous fold=1 model=node_only seed=0: "
            "RuntimeError: boom "
            "second line") in [r.getMessage() for r in caplog.records
                               if r.name == "ilcrf_pyro.distributed"]
    table = json.loads((tmp_path / "table2.json").read_text())["office"]
    assert [f["fold"] for f in table["failures"]] == [1]
    details = json.loads((tmp_path / "cornell_office.json").read_text())
    assert details["rows"]["node_only"]["per_fold"][1] is None
    assert details["rows"]["node_only"]["per_fold"][0] is not None
    assert all(v is not None for v in details["rows"]["node_only_raw"]["per_fold"])
    assert "1 task(s) failed" in (tmp_path / "table2.md").read_text()
    assert not list((tmp_path / "tasks" / "cornell_office").glob("*_fold-1_model-node_only_seed-*"))


def test_failed_thor_folds_are_left_out_of_the_table(monkeypatch):
    rooms = main_thor_rooms()
    real = thor_evaluation.evaluate_fold
    failing = {0}

    def flaky(train, test, *args, fold_seed, **kwargs):
        if fold_seed in {thor_evaluation.derived_seed(0, f) for f in failing}:
            raise RuntimeError("fold lost")
        return real(train, test, *args, fold_seed=fold_seed, **kwargs)

    monkeypatch.setattr(thor_evaluation, "evaluate_fold", flaky)
    result = thor_evaluation.thor_labeling_cv(rooms, num_folds=2, settings=TINY_THOR,
                                              progress=False)
    assert result["failures"] == [{"fold": 0, "seed": 0, "error": "RuntimeError: fold lost"}]
    assert result["rows"]["ilcrf"]["per_fold"][0] is None
    assert result["rows"]["ilcrf"]["num_segments"] == result["num_segments"] > 0
    assert "1 fold(s) failed" in thor_evaluation.format_thor_table(result)
    assert result["paired"] == {}  # a paired test needs every fold
    assert "| 0 | failed |" in thor_evaluation.format_thor_table(result)
    failing.add(1)
    result = thor_evaluation.thor_labeling_cv(rooms, num_folds=2, settings=TINY_THOR,
                                              progress=False)
    assert len(result["failures"]) == 2 and result["rows"]["ilcrf"] is None
    assert "| Our ILCRF | n/a | n/a | n/a |" in thor_evaluation.format_thor_table(result)
