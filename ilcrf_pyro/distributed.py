"""Independent tasks on ``dask.distributed``, in-process, or resumed from their files.

:func:`run_tasks` runs ``function(*task.args, **task.kwargs)`` for every :class:`Task`:

* where: ``scheduler`` (``"tcp://HOST:PORT"``) connects to an existing
  ``dask.distributed`` cluster; else ``workers=1`` runs in this process, in task order;
  else the environment's ``DASK_SCHEDULER_ADDRESS`` (when ``workers`` is None) names the
  cluster; else a ``LocalCluster`` of ``workers`` (default: one per core) single-threaded
  worker processes runs them and is closed afterwards. Each task runs with one torch
  thread. A script that starts a ``LocalCluster`` must guard its entry point (``if
  __name__ == "__main__":``), since the worker processes are spawned.
* results: in task order, identical wherever they ran as long as a task's randomness
  depends only on its arguments (seeds), never on the process or the worker.
* files: with ``results_dir``, each finished task's result is written atomically, as
  soon as it completes, to ``results_dir/<task.name>.json`` (``{"key": ..., "result":
  ...}``; results must be JSON values, and the returned ones are their JSON round trip,
  so that fresh and resumed runs return equal values); ``resume=True`` loads the tasks
  whose file holds their key instead of running them (an unreadable file is rerun).
* failures: a task that raises is reported (:class:`TaskFailure`: its key, the
  exception's type, message and traceback) and the others go on; its result is None and
  it writes no file, so a resumed run retries it.

The experiment scripts share their command-line side: :func:`add_task_options` (``--workers``
/ ``--serial`` / ``--scheduler``, ``--resume``) and :func:`report_failures`.
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import json
import logging
import os
import re
import shutil
import time
import traceback
import uuid
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tqdm import tqdm

from ilcrf_pyro.io import atomic_write_text

logger = logging.getLogger(__name__)

SCHEDULER_ENV = "DASK_SCHEDULER_ADDRESS"
_ADDRESS = re.compile(r"^(tcp|tls|ws|wss|ucx|inproc)://\S+$")
_HOST_PORT = re.compile(r"^(tcp|tls|ws|wss)://(\[[0-9a-fA-F:.]+\]|[^\s:/\[\]]+):\d+/?$")
_UNSAFE = re.compile(r"[^A-Za-z0-9._@=+-]+")


@dataclass(frozen=True)
class Task:
    """One unit of work: ``function(*args, **kwargs)``, identified by ``key``.

    Args:
        key: JSON scalars naming the task, e.g. ``{"fold": 0, "model": "ilcrf",
            "seed": 0}``; distinct within one run.
        args, kwargs: the function's arguments (picklable).
    """

    key: dict
    args: tuple = ()
    kwargs: dict = field(default_factory=dict)

    @property
    def name(self) -> str:
        """A stable, filesystem-safe function of ``key``: ``fold-0_model-ilcrf_seed-0_<hash>``
        (the hash of the key's JSON keeps keys apart that differ in unsafe characters)."""
        text = "_".join(f"{k}-{v}" for k, v in self.key.items())
        digest = hashlib.sha1(_key_json(self.key).encode()).hexdigest()[:8]
        return f"{_UNSAFE.sub('-', text)[:120]}_{digest}"


@dataclass(frozen=True)
class TaskFailure:
    """A task that raised: its key, the exception's type name, message and traceback text."""

    key: dict
    type: str
    message: str
    traceback: str = ""

    @property
    def error(self) -> str:
        """``"Type: message"``."""
        return f"{self.type}: {self.message}"

    def __str__(self) -> str:
        return " ".join(f"{k}={v}" for k, v in self.key.items()) + f": {self.error}"


@dataclass
class TaskReport:
    """What :func:`run_tasks` did.

    Attributes:
        results: one per task, in task order; None where the task failed.
        failures: the failed tasks, in task order.
        resumed: how many results were loaded from ``results_dir`` instead of run.
        seconds: wall time of the whole call.
    """

    results: list
    failures: list[TaskFailure]
    resumed: int = 0
    seconds: float = 0.0

    @property
    def ok(self) -> bool:
        return not self.failures


def run_tasks(tasks: Sequence[Task], function: Callable, *, scheduler: str | None = None,
              workers: int | None = None, results_dir: str | os.PathLike | None = None,
              resume: bool = False, progress: bool = True,
              description: str = "tasks") -> TaskReport:
    """Run every task (module docstring) and report results and failures.

    Args:
        tasks: the tasks (distinct keys).
        function: called as ``function(*task.args, **task.kwargs)``; on a cluster it must be
            importable by the workers (a module-level function of an installed package).
        scheduler: address of an existing scheduler, ``"tcp://HOST:PORT"``; given, it is
            used whatever ``workers`` says.
        workers: without ``scheduler``: 1 runs in this process; n > 1 a ``LocalCluster`` of
            n processes (at most one per task); None: ``$DASK_SCHEDULER_ADDRESS`` if set,
            else a ``LocalCluster`` with one process per core.
        results_dir: where each result is written (``<task.name>.json``).
        resume: load the tasks already written to ``results_dir`` instead of running them.
        progress: one tqdm bar over all tasks (resumed ones count as done at start).
        description: the bar's label.
    """
    start = time.perf_counter()
    tasks = list(tasks)
    _check(tasks, scheduler, workers, results_dir, resume)
    if scheduler is None and workers is None:
        scheduler = os.environ.get(SCHEDULER_ENV) or None
        if scheduler is not None:
            _check_address(scheduler, f"${SCHEDULER_ENV}")
    folder = None if results_dir is None else Path(results_dir)
    results: list = [None] * len(tasks)
    failed: dict[int, TaskFailure] = {}
    pending = []
    for index, task in enumerate(tasks):
        loaded = _load(folder, task) if resume else None
        if loaded is not None:
            results[index] = loaded[0]
            continue
        if folder is not None:  # a stale file of an earlier run must not survive a failure
            (folder / f"{task.name}.json").unlink(missing_ok=True)
        pending.append(index)
    bar = tqdm(total=len(tasks), initial=len(tasks) - len(pending), desc=description,
               disable=not progress)

    def finish(index: int, outcome: tuple[bool, Any]) -> None:
        done, value = outcome
        if done:
            try:
                results[index] = _store(folder, tasks[index], value)
            except (TypeError, ValueError, OSError) as error:
                done, value = False, _describe(error)
        if not done:
            failed[index] = TaskFailure(tasks[index].key, **value)
        bar.update()

    if pending and scheduler is None and workers == 1:
        for index in pending:
            finish(index, _call(function, tasks[index].args, tasks[index].kwargs))
    elif pending:
        _run_on_cluster(tasks, pending, function, scheduler, workers, finish)
    bar.close()
    return TaskReport(results, [failed[i] for i in sorted(failed)],
                      resumed=len(tasks) - len(pending), seconds=time.perf_counter() - start)


def results_folder(path: str | os.PathLike, settings: dict, *, resume: bool) -> Path:
    """Prepare ``path`` as a ``results_dir`` for a run with ``settings`` (JSON values).

    Without ``resume`` the folder is emptied (stale results never leak in); with it, the
    folder must have been written with the same ``settings`` (its ``settings.json``),
    else ValueError: resuming would mix results of different runs.
    """
    path = Path(path)
    record = path / "settings.json"
    wanted = json.loads(json.dumps(settings))
    if resume and record.exists():
        try:
            written = json.loads(record.read_text())
        except (OSError, ValueError):
            written = None
        if written != wanted:
            raise ValueError(f"--resume: {path} holds results of other settings "
                             f"({written}); rerun without --resume or use another --out")
    elif not resume and path.exists():
        shutil.rmtree(path)
    path.mkdir(parents=True, exist_ok=True)
    atomic_write_text(record, json.dumps(wanted, indent=2) + "\n")
    return path


def add_task_options(parser: argparse.ArgumentParser) -> None:
    """Add ``--workers N`` / ``--serial`` / ``--scheduler ADDRESS`` (at most one; they give
    ``args.workers`` and ``args.scheduler`` for :func:`run_tasks`) and ``--resume``."""
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--workers", type=_positive_int, default=None,
                       help="processes of a local Dask cluster (default: one per core; "
                            "1: in this process)")
    group.add_argument("--serial", dest="workers", action="store_const", const=1,
                       help="run every task in this process (= --workers 1)")
    group.add_argument("--scheduler", default=None, metavar="ADDRESS",
                       help=f"an existing Dask scheduler, tcp://HOST:PORT (default: "
                            f"${SCHEDULER_ENV} if set)")
    parser.add_argument("--resume", action="store_true",
                        help="keep the task results already in OUT/tasks/, run the rest")


def report_failures(failures: list[dict]) -> int:
    """Log one error per failed task on the ``ilcrf_pyro.distributed`` logger, ``task
    failed: fold=2 model=ilcrf seed=0: Type: message`` (``failures``: the task's key with
    ``"error"``, as the experiments store them; with no logging set up, Python prints it
    to stderr); return the exit status: 1 if any failed, else 0."""
    for failure in failures:
        key = " ".join(f"{k}={v}" for k, v in failure.items() if k != "error")
        error = " ".join(str(failure["error"]).split())
        logger.error("task failed: %s: %s", key, error)
    return 1 if failures else 0


def _positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def _check(tasks: list[Task], scheduler, workers, results_dir, resume: bool) -> None:
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int)
                                or workers < 1):
        raise ValueError(f"workers must be an integer >= 1 (1: in this process) or None "
                         f"(one per core), got {workers!r}")
    if scheduler is not None:
        _check_address(scheduler, "scheduler")
    if resume and results_dir is None:
        raise ValueError("resume=True needs results_dir (where the results were written)")
    names = [task.name for task in tasks]
    if len(set(names)) != len(names):
        raise ValueError("task keys must be distinct, got duplicates: " + ", ".join(
            sorted({_key_json(t.key) for t, n in zip(tasks, names, strict=True)
                    if names.count(n) > 1})))


def _check_address(address, what: str) -> None:
    if not isinstance(address, str) or not _ADDRESS.match(address) or (
            address.split("://")[0] in ("tcp", "tls", "ws", "wss")
            and not _HOST_PORT.match(address)):
        raise ValueError(f"{what} must be a scheduler address such as 'tcp://HOST:PORT', got "
                         f"{address!r}")


def _key_json(key: dict) -> str:
    return json.dumps(key, sort_keys=True)


def _call(function: Callable, args: tuple, kwargs: dict) -> tuple[bool, Any]:
    """``(True, result)``, or ``(False, {"type", "message", "traceback"})`` if it raised;
    with one torch thread (restored after, for in-process runs)."""
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        return True, function(*args, **kwargs)
    except Exception as error:
        return False, _describe(error)
    finally:
        torch.set_num_threads(threads)


def _describe(error: BaseException) -> dict:
    return {"type": type(error).__name__, "message": str(error),
            "traceback": "".join(traceback.format_exception(error))}


def _run_on_cluster(tasks: list[Task], pending: list[int], function: Callable,
                    scheduler: str | None, workers: int | None,
                    finish: Callable[[int, tuple[bool, Any]], None]) -> None:
    from distributed import as_completed

    with _client(scheduler, min(workers or os.cpu_count() or 1, len(pending))) as client:
        args = _scatter_data(client, [tasks[i].args for i in pending])
        futures = {client.submit(_call, function, a, tasks[i].kwargs, pure=False,
                                 key=f"{tasks[i].name}-{uuid.uuid4().hex[:12]}"): i
                   for i, a in zip(pending, args, strict=True)}
        for future in as_completed(futures):
            index = futures.pop(future)
            try:
                outcome = future.result()
            except Exception as error:  # the worker died, the task was cancelled, ...
                outcome = False, _describe(error)
            finish(index, outcome)


def _scatter_data(client, args: list[tuple]) -> list[tuple]:
    """``args`` with each positional argument that is not a plain scalar replaced by a
    future of it, each object (by identity) scattered to the cluster once: data travel
    outside the task graphs (Dask warns of graphs over 10 MB), and data that several
    tasks hold (a fold's scenes, which every row of the fold reads) travel once."""
    data = {id(a): a for task_args in args for a in task_args
            if not isinstance(a, (str, int, float, bool, type(None)))}
    if not data:
        return args
    futures = dict(zip(data, client.scatter(list(data.values()), hash=False), strict=True))
    return [tuple(futures.get(id(a), a) for a in task_args) for task_args in args]


@contextlib.contextmanager
def _client(scheduler: str | None, workers: int) -> Iterator:
    from distributed import Client, LocalCluster

    if scheduler is not None:
        with Client(scheduler) as client:
            yield client
        return
    import dask

    # Dask's nanny sets MALLOC_TRIM_THRESHOLD_ in its workers, which turns off glibc's
    # adaptive mmap threshold: every tensor over 128 KiB then costs an mmap / munmap and
    # page faults (the Cornell context fits ran twice as long in the kernel as in Python).
    # Unset here, for the clusters this module starts.
    with dask.config.set({"distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None}), \
            LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                         dashboard_address=None) as cluster, Client(cluster) as client:
        yield client


def _load(folder: Path | None, task: Task) -> tuple[Any] | None:
    """``(result,)`` from the task's file if it holds its key; else None."""
    if folder is None:
        return None
    try:
        record = json.loads((folder / f"{task.name}.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(record, dict) or "result" not in record or \
            record.get("key") != json.loads(json.dumps(task.key)):
        return None
    return (record["result"],)


def _store(folder: Path | None, task: Task, result: Any) -> Any:
    """Write ``result`` to the task's file (if ``folder``); return its JSON round trip."""
    if folder is None:
        return result
    text = json.dumps({"key": task.key, "result": result}, allow_nan=True)
    atomic_write_text(folder / f"{task.name}.json", text + "\n")
    return json.loads(text)["result"]


__all__ = ["SCHEDULER_ENV", "Task", "TaskFailure", "TaskReport", "add_task_options",
           "report_failures", "results_folder", "run_tasks"]
