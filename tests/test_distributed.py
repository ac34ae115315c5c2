"""Independent tasks on dask.distributed (``ilcrf_pyro.distributed``) and the experiments
that run on it: the same numbers serially and on a 2-worker ``LocalCluster``, failures
reported per task, ``--resume``, an existing scheduler given by argument or environment.

Task functions live in ``tests/_distributed_tasks.py``, which the workers import (they
inherit pytest's ``sys.path``). Clusters are started by fixtures and tests only, never at
import time, since their worker processes are spawned and re-import the main module.
"""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from _distributed_tasks import environment, logged_square, process_id, shifted_length, square

from ilcrf_pyro.arrangement import evaluation
from ilcrf_pyro.distributed import SCHEDULER_ENV, Task, results_folder, run_tasks

SCRIPT = Path(__file__).resolve().parents[1] / "experiments" / "arrangement.py"
QUICK_ARGS = ["--dataset", "synthetic", "--quick"]
#: The variants of the serial-against-Dask Table 3 run.
MODELS = ("crf", "ilcrf_h", "ilcrf")


@pytest.fixture(scope="module")
def cluster():
    """A 2-worker LocalCluster (one thread each) standing in for an existing cluster."""
    from distributed import LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address=None) as local:
        yield local


def worker_pids(cluster) -> set[int]:
    from distributed import Client

    with Client(cluster) as client:
        return set(client.run(os.getpid).values())


@pytest.fixture(scope="module")
def table3():
    """experiments/arrangement.py as a module (its ``main`` runs in this process)."""
    spec = importlib.util.spec_from_file_location("table3_script", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def comparable(folder: Path) -> tuple[dict, str]:
    """table3.json without its run time and run settings, and predictions.json."""
    summary = json.loads((folder / "table3.json").read_text())
    summary.pop("seconds")
    summary.pop("settings")
    return summary, (folder / "predictions.json").read_text()


def test_quick_table3_is_identical_serially_and_on_two_workers(table3, tmp_path):
    """CRF, ILCRF-H and ILCRF and the oracle rows of both (every variant's quick run is
    ``tests/test_arrangement_experiments.py``'s)."""
    args = [*QUICK_ARGS, "--models", ",".join(MODELS)]
    assert table3.main([*args, "--out", str(tmp_path / "serial"), "--serial"]) == 0
    done = subprocess.run([sys.executable, str(SCRIPT), *args, "--out",
                           str(tmp_path / "dask"), "--workers", "2"], capture_output=True,
                          text=True, timeout=240, env={**os.environ, "OMP_NUM_THREADS": "1"})
    assert done.returncode == 0, done.stderr
    serial, dask = comparable(tmp_path / "serial"), comparable(tmp_path / "dask")
    assert serial == dask
    assert serial[0]["failures"] == []
    assert json.loads((tmp_path / "dask" / "table3.json").read_text())["settings"][
        "workers"] == 2
    # and the oracle rows
    variants = len(MODELS) + len(table3.ORACLE_MODES) * len(table3.ORACLE_MODELS)
    assert len(list((tmp_path / "dask" / "tasks").glob("fold-*.json"))) == 2 * variants


def test_the_local_workers_keep_glibcs_adaptive_malloc(monkeypatch):
    """Dask's nanny would set MALLOC_TRIM_THRESHOLD_ (a page fault storm for few-MB
    tensors); the clusters run_tasks starts leave it unset, and Dask's other worker
    settings (one BLAS thread) stay."""
    monkeypatch.delenv("MALLOC_TRIM_THRESHOLD_", raising=False)
    tasks = [Task({"name": name}, (name,)) for name in ("MALLOC_TRIM_THRESHOLD_",
                                                        "OMP_NUM_THREADS")]
    report = run_tasks(tasks, environment, workers=2, progress=False)
    assert report.results == [None, "1"]


def test_data_travel_outside_the_task_graphs(cluster, recwarn):
    """12 MB that three tasks hold, and 12 MB of a task alone, are scattered (the shared
    object once): no task's graph is over Dask's 10 MB warning threshold ("Sending large
    graph"), and every task sees its data."""
    data = bytes(12_000_000)
    tasks = [Task({"shift": k}, (data, k)) for k in range(3)]
    tasks.append(Task({"shift": 3}, (bytes(12_000_001), 3)))
    report = run_tasks(tasks, shifted_length, scheduler=cluster.scheduler_address,
                       progress=False)
    assert report.results == [12_000_000, 12_000_001, 12_000_002, 12_000_004] and report.ok
    assert not [w for w in recwarn if "large graph" in str(w.message)]


def test_a_failing_task_is_reported_and_the_others_complete(tmp_path):
    tasks = [Task({"i": i}, (i,), {"fail": i == 2}) for i in (1, 2, 3)]
    report = run_tasks(tasks, square, workers=2, results_dir=tmp_path, progress=False)
    assert report.results == [1, None, 9] and not report.ok
    (failure,) = report.failures
    assert failure.key == {"i": 2} and failure.type == "ValueError"
    assert failure.message == "cannot square 2" and "Traceback" in failure.traceback
    assert str(failure) == "i=2: ValueError: cannot square 2"
    assert sorted(p.name for p in tmp_path.glob("*.json")) == sorted(
        f"{tasks[i].name}.json" for i in (0, 2))  # no file: a resumed run retries it
    serial = run_tasks(tasks, square, workers=1, progress=False)
    assert serial.results == report.results
    assert [(f.key, f.error) for f in serial.failures] == [(f.key, f.error)
                                                          for f in report.failures]


@pytest.mark.parametrize("where", ["serial", "cluster"])
def test_resume_runs_only_missing_or_unreadable_results(where, request, tmp_path):
    place = {"workers": 1} if where == "serial" else {
        "scheduler": request.getfixturevalue("cluster").scheduler_address}
    log, folder = tmp_path / "calls.txt", tmp_path / "results"
    tasks = [Task({"x": x}, (x, str(log))) for x in range(4)]
    first = run_tasks(tasks, logged_square, results_dir=folder, progress=False, **place)
    assert first.ok and first.resumed == 0
    assert sorted(log.read_text().split()) == ["0", "1", "2", "3"]
    (folder / f"{tasks[1].name}.json").unlink()
    (folder / f"{tasks[2].name}.json").write_text('{"key": {"x": 2}, "res')  # corrupt
    log.unlink()
    again = run_tasks(tasks, logged_square, results_dir=folder, resume=True, progress=False,
                      **place)
    assert sorted(log.read_text().split()) == ["1", "2"]
    assert again.results == first.results and again.resumed == 2
    assert json.loads((folder / f"{tasks[2].name}.json").read_text()) == {
        "key": {"x": 2}, "result": {"x": 2, "square": 4}}
    log.unlink()
    run_tasks(tasks, logged_square, results_dir=folder, resume=True, progress=False, **place)
    assert not log.exists()  # everything written: nothing reruns


def test_an_existing_scheduler_by_argument_or_environment(cluster, monkeypatch):
    workers = worker_pids(cluster)
    tasks = [Task({"n": n}) for n in range(4)]
    remote = run_tasks(tasks, process_id, scheduler=cluster.scheduler_address, progress=False)
    assert set(remote.results) <= workers and os.getpid() not in remote.results
    monkeypatch.setenv(SCHEDULER_ENV, cluster.scheduler_address)
    assert set(run_tasks(tasks, process_id, progress=False).results) <= workers
    # an explicit --serial / workers=1 still runs here
    assert set(run_tasks(tasks, process_id, workers=1, progress=False).results) == {
        os.getpid()}
    monkeypatch.setenv(SCHEDULER_ENV, "localhost:8786")
    with pytest.raises(ValueError, match=SCHEDULER_ENV):
        run_tasks(tasks, process_id, progress=False)


@pytest.mark.parametrize(("arguments", "match"), [
    ({"workers": 0}, "workers"), ({"workers": -2}, "workers"), ({"workers": True}, "workers"),
    ({"workers": 1.5}, "workers"), ({"scheduler": "localhost:8786"}, "scheduler"),
    ({"scheduler": "tcp://localhost"}, "scheduler"), ({"scheduler": 8786}, "scheduler"),
    ({"workers": 1, "resume": True}, "results_dir"),
])
def test_bad_arguments_are_value_errors(arguments, match):
    with pytest.raises(ValueError, match=match):
        run_tasks([Task({"x": 1}, (1,))], square, progress=False, **arguments)


def test_task_names_are_stable_safe_and_distinct():
    task = Task({"fold": 0, "model": "ilcrf@0.1", "seed": 3})
    assert task.name == Task({"fold": 0, "model": "ilcrf@0.1", "seed": 3}).name
    assert task.name.startswith("fold-0_model-ilcrf@0.1_seed-3_")
    odd = [Task({"model": "a/b"}), Task({"model": "a b"}), Task({"model": "a:b"})]
    names = [t.name for t in odd]
    assert len(set(names)) == 3 and all("/" not in n and " " not in n for n in names)
    with pytest.raises(ValueError, match="distinct"):
        run_tasks([Task({"x": 1}, (1,)), Task({"x": 1}, (2,))], square, workers=1,
                  progress=False)


def test_results_folder_clears_or_checks_settings(tmp_path):
    folder = results_folder(tmp_path / "tasks", {"seed": 0}, resume=False)
    (folder / "stale.json").write_text("{}")
    assert results_folder(folder, {"seed": 0}, resume=True) == folder
    assert (folder / "stale.json").exists()
    with pytest.raises(ValueError, match="other settings"):
        results_folder(folder, {"seed": 1}, resume=True)
    results_folder(folder, {"seed": 1}, resume=False)
    assert not (folder / "stale.json").exists()


def test_table3_script_reports_failures_and_resumes(table3, tmp_path, monkeypatch, capsys,
                                                     caplog):
    calls = []
    original = evaluation.evaluate_fold

    def flaky(variant, *args, **kwargs):
        calls.append(variant.name)
        if variant.name == "obj" and broken:
            raise RuntimeError("disk on fire")
        return original(variant, *args, **kwargs)

    monkeypatch.setattr(evaluation, "evaluate_fold", flaky)
    argv = [*QUICK_ARGS, "--models", "chance,obj", "--out", str(tmp_path), "--serial"]
    broken = True
    assert table3.main(argv) == 1
    assert "task failed: fold=0 model=obj seed=0: RuntimeError: disk on fire" in [
        r.getMessage() for r in caplog.records if r.name == "ilcrf_pyro.distributed"]
    summary = json.loads((tmp_path / "table3.json").read_text())
    assert [f["model"] for f in summary["failures"]] == ["obj", "obj"]
    assert summary["partially_filled"]["obj"]["location_m"] is None
    assert summary["partially_filled"]["chance"]["location_m"] > 0
    assert len(list((tmp_path / "tasks").glob("fold-*.json"))) == 2  # chance's two folds

    broken, calls[:] = False, []
    assert table3.main([*argv, "--resume"]) == 0
    assert calls == ["obj", "obj"]  # only the failed tasks rerun
    resumed = comparable(tmp_path)
    assert resumed[0]["failures"] == []
    calls[:] = []
    assert table3.main(argv) == 0 and calls == ["chance", "obj", "chance", "obj"]
    assert comparable(tmp_path) == resumed
    assert table3.main([*argv, "--resume", "--seed", "1"]) == 2
    assert "other settings" in capsys.readouterr().err


def test_cross_validate_runs_seeds_as_tasks():
    from ilcrf_pyro.data import make_synthetic
    from ilcrf_pyro.spec import load_model

    rooms = make_synthetic(4, seed=0)
    chance = load_model("chance")
    one = evaluation.cross_validate([chance], rooms, num_folds=2, progress=False)
    two = evaluation.cross_validate([chance], rooms, num_folds=2, seeds=[0, 1],
                                    progress=False)
    assert one["seeds"] == [0] and two["seeds"] == [0, 1] and two["failures"] == []
    for scenario, rows in two["table"].items():
        alone, row = one["table"][scenario]["chance"], rows["chance"]
        assert "per_seed" not in alone and len(row["per_seed"]) == 2
        assert row["per_seed"][0] == pytest.approx([alone["location_m"], alone["height_m"]],
                                                   abs=1e-5)
        assert row["location_m"] == pytest.approx(
            sum(loc for loc, _ in row["per_fold"]) / 2, abs=1e-4)  # per_fold is rounded
    assert {r["seed"] for r in two["predictions"]["chance"]} == {0, 1}
    assert [r for r in two["predictions"]["chance"] if r["seed"] == 0] == \
        one["predictions"]["chance"]
    with pytest.raises(ValueError, match="seeds"):
        evaluation.cross_validate([chance], rooms, num_folds=2, seeds=[1, 1], progress=False)


def test_failures_reach_stderr_without_logging_set_up():
    """A script that sets up no logging still shows the failure lines (Python's last-resort
    handler prints warnings and errors to stderr)."""
    import subprocess
    import sys

    code = ("import sys; from ilcrf_pyro.distributed import report_failures; "
            "sys.exit(report_failures([{'fold': 0, 'model': 'obj', 'error': 'E: x\\n y'}]))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 1
    assert done.stderr == "task failed: fold=0 model=obj: E: x y\n"
