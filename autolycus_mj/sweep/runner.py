"""Run a list of independent tasks on a Dask cluster (or serially), writing each result as it finishes.

A sweep folder holds::

    sweep.json        the manifest: kind, arguments, every task's id and payload (written before any task runs)
    tasks/ID.json     one record per finished task (status ok or failed), written atomically when it finishes
    runs/ID/...       files a task returned (a training run folder, a diagnosis report), written before its record

A record is the commit marker: a task counts as done only when its record exists, and its files are written
before it. ``resume=True`` reloads the manifest (it must describe the same tasks), keeps the ``ok`` records
and runs the rest (failed ones included). Nothing on the workers needs the sweep folder: a task gets its payload
and returns its result and files, so the same code runs with or without a shared file system.

Clusters: ``"serial"`` (no Dask: the tasks run one after another in this process), ``"local"`` (a
``LocalCluster`` of worker processes, one thread each, every socket on 127.0.0.1, no dashboard), or a scheduler
address ``tcp://HOST:PORT`` (any Dask cluster: dask-jobqueue on Slurm/PBS, dask-kubernetes, hand-started).
A task that raises is retried ``retries`` times (Dask ``retries=``); a task whose worker dies is rescheduled by
the scheduler and reported failed (``KilledWorker``) once it has been on ``distributed.scheduler.allowed-failures``
dying workers (the local cluster sets that to ``retries + 1``; a remote scheduler keeps its own setting).
"""

from __future__ import annotations

import dataclasses
import importlib
import json
import logging
import math
import os
import socket
import sys
import time
import traceback
import uuid
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from autolycus_mj.atomic import atomic_write_bytes, atomic_write_text

__all__ = ["Task", "SweepError", "SweepFolder", "run_tasks", "jsonable", "dumps"]

MANIFEST = "sweep.json"
TASKS_DIR = "tasks"
RUNS_DIR = "runs"
SCHEMA = 1


class SweepError(ValueError):
    """A sweep cannot start or resume (the message names the folder, file or key)."""


@dataclasses.dataclass(frozen=True)
class Task:
    """One unit of work: ``fn`` ("module:function", called as ``fn(payload)`` on a worker) and its payload."""

    id: str
    fn: str
    payload: dict[str, Any]
    # sent to the worker with the payload but not kept in the manifest (e.g. a campaign's file contents)
    data: dict[str, Any] | None = dataclasses.field(default=None, compare=False, repr=False)

    def worker_payload(self) -> dict[str, Any]:
        return {**self.payload, **(self.data or {})}


# ------------------------------------------------------------------------------------------------------ JSON


def jsonable(o: Any) -> Any:
    """Plain JSON values: numpy scalars/arrays converted, non-finite floats as None, paths as strings."""
    if isinstance(o, Mapping):
        return {str(k): jsonable(v) for k, v in o.items()}
    if isinstance(o, list | tuple):
        return [jsonable(v) for v in o]
    if isinstance(o, np.ndarray):
        return jsonable(o.tolist())
    if isinstance(o, np.generic):
        return jsonable(o.item())
    if isinstance(o, float):
        return o if math.isfinite(o) else None
    if isinstance(o, Path):
        return str(o)
    if o is None or isinstance(o, bool | int | str):
        return o
    raise TypeError(f"not JSON serialisable: {type(o).__name__} {o!r}")


def dumps(o: Any) -> str:
    return json.dumps(jsonable(o), indent=2, allow_nan=False) + "\n"


# ---------------------------------------------------------------------------------------------------- folder


def _safe_rel(rel: str, where: str) -> Path:
    p = Path(rel)
    if p.is_absolute() or ".." in p.parts or not p.parts:
        raise SweepError(f"{where}: refusing to write file {rel!r} outside the task folder")
    return p


class SweepFolder:
    """The sweep folder: manifest, per-task records and files (see the module docstring)."""

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)

    @property
    def manifest_path(self) -> Path:
        return self.root / MANIFEST

    def record_path(self, task_id: str) -> Path:
        return self.root / TASKS_DIR / f"{task_id}.json"

    def task_dir(self, task_id: str) -> Path:
        return self.root / RUNS_DIR / task_id

    def prepare(self, kind: str, args: Mapping[str, Any], tasks: Sequence[Task], *, resume: bool) -> dict[str, dict]:
        """Check the folder before any work and write the manifest; returns the ``ok`` records kept (resume).

        Without ``resume`` the folder must not exist or be empty; with it, it must hold a manifest of the same
        kind and tasks (the arguments that do not change the tasks, such as the cluster, may differ).
        """
        root = self.root
        if root.exists() and not root.is_dir():
            raise SweepError(f"--out {root}: exists and is not a folder")
        ids = [t.id for t in tasks]
        if len(set(ids)) != len(ids):
            dup = sorted({i for i in ids if ids.count(i) > 1})
            raise SweepError(f"duplicate task ids {dup}")
        manifest = {"schema": SCHEMA, "kind": kind, "args": jsonable(dict(args)),
                    "tasks": [{"id": t.id, "fn": t.fn, "payload": jsonable(t.payload)} for t in tasks]}
        kept: dict[str, dict] = {}
        if root.is_dir() and any(root.iterdir()):
            if not resume:
                raise SweepError(f"--out {root}: folder exists and is not empty (use --resume to continue the sweep "
                                 "it holds, or choose another folder)")
            if not self.manifest_path.is_file():
                raise SweepError(f"--resume: {self.manifest_path} does not exist, so {root} holds no sweep")
            try:
                old = json.loads(self.manifest_path.read_text(encoding="utf-8"))
            except (OSError, json.JSONDecodeError) as exc:
                raise SweepError(f"--resume: cannot read {self.manifest_path}: {exc}") from exc
            if old.get("kind") != kind:
                raise SweepError(f"--resume: {self.manifest_path} is a {old.get('kind')!r} sweep, not {kind!r}")
            old_tasks = {t["id"]: t for t in old.get("tasks", [])}
            new_tasks = {t["id"]: t for t in manifest["tasks"]}
            if old_tasks != new_tasks:
                diff = sorted(set(old_tasks) ^ set(new_tasks)) or sorted(
                    k for k in new_tasks if old_tasks[k] != new_tasks[k])
                raise SweepError(f"--resume: the tasks differ from those in {self.manifest_path} "
                                 f"(first differing task ids: {diff[:5]}); resume with the same arguments")
            for t in tasks:
                rec = self.read_record(t.id)
                if rec is not None and rec.get("status") == "ok":
                    kept[t.id] = rec
        root.mkdir(parents=True, exist_ok=True)
        probe = root / f".write-test-{os.getpid()}"
        try:
            probe.write_bytes(b"")
            probe.unlink()
        except OSError as exc:
            raise SweepError(f"--out {root}: not writable: {exc}") from exc
        atomic_write_text(self.manifest_path, dumps(manifest))
        return kept

    def read_record(self, task_id: str) -> dict[str, Any] | None:
        p = self.record_path(task_id)
        if not p.is_file():
            return None
        try:
            rec = json.loads(p.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError):
            return None  # unreadable: run the task again
        return rec if isinstance(rec, dict) else None

    def write_result(self, task: Task, out: Mapping[str, Any]) -> dict[str, Any]:
        """Write the task's files, then its ``ok`` record (the commit marker)."""
        files: Mapping[str, bytes] = out.get("files") or {}
        base = self.task_dir(task.id)
        for rel, data in files.items():
            atomic_write_bytes(base / _safe_rel(rel, f"task {task.id}"), data)
        rec = {"id": task.id, "status": "ok", "payload": task.payload, "result": out["result"],
               "files": sorted(files), "wall_time_s": out.get("wall_time_s"), "host": out.get("host"),
               "pid": out.get("pid"), "finished_at": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
        rec = jsonable(rec)
        atomic_write_text(self.record_path(task.id), dumps(rec))
        return rec

    def write_failure(self, task: Task, error: str, detail: str = "") -> dict[str, Any]:
        rec = jsonable({"id": task.id, "status": "failed", "payload": task.payload, "error": error,
                        "traceback": detail, "finished_at": time.strftime("%Y-%m-%dT%H:%M:%S%z")})
        atomic_write_text(self.record_path(task.id), dumps(rec))
        return rec


# ------------------------------------------------------------------------------------------------ the worker


def execute(fn: str, payload: Mapping[str, Any]) -> dict[str, Any]:
    """Run one task (on a worker): ``{"result", "files", "wall_time_s", "host", "pid"}``."""
    module, _, name = fn.partition(":")
    func: Callable[[Mapping[str, Any]], dict[str, Any]] = getattr(importlib.import_module(module), name)
    t0 = time.perf_counter()
    out = func(payload)
    wall = time.perf_counter() - t0
    return {"result": out.get("result", {}), "files": out.get("files", {}), "wall_time_s": round(wall, 4),
            "host": socket.gethostname(), "pid": os.getpid()}


# -------------------------------------------------------------------------------------------------- progress


class Progress:
    """One status line on stderr: done / running / failed of total, and the ETA (from the throughput so far)."""

    def __init__(self, label: str, total: int, skipped: int, enabled: bool = True) -> None:
        self.label, self.total, self.skipped = label, total, skipped
        self.done = self.failed = self.running = 0
        self.t0 = time.perf_counter()
        self.enabled = enabled
        self.tty = sys.stderr.isatty()
        self._last = ""

    def eta(self) -> str:
        finished = self.done + self.failed
        left = self.total - self.skipped - finished
        if left <= 0:
            return "0 s"
        if finished == 0:
            return "?"
        return f"{(time.perf_counter() - self.t0) / finished * left:.0f} s"

    def line(self) -> str:
        elapsed = time.perf_counter() - self.t0
        resumed = f" ({self.skipped} kept from before)" if self.skipped else ""
        return (f"[sweep {self.label}] {self.done + self.skipped}/{self.total} done{resumed}, {self.running} running, "
                f"{self.failed} failed, {elapsed:.0f} s elapsed, ETA {self.eta()}")

    def update(self, force: bool = False) -> None:
        if not self.enabled:
            return
        text = self.line()
        key = text.split(" s elapsed")[0].rsplit(",", 1)[0]  # redraw on a tty; on a pipe only when counts change
        if self.tty:
            print("\r" + text.ljust(len(self._last)), end="", file=sys.stderr, flush=True)
            self._last = text
        elif force or key != self._last:
            print(text, file=sys.stderr, flush=True)
            self._last = key

    def close(self) -> None:
        if self.enabled and self.tty:
            print(file=sys.stderr, flush=True)


# ---------------------------------------------------------------------------------------------------- cluster


def open_client(cluster: str, workers: int | None, retries: int) -> tuple[Any, Callable[[], None]]:
    """A ``distributed.Client`` for ``"local"`` or a scheduler address, and a function closing what was opened."""
    try:
        import dask
        from distributed import Client, LocalCluster
    except ImportError as exc:  # pragma: no cover - the 'sweep' extra is installed by scripts/setup.sh
        raise RuntimeError("Dask is not installed: pip install 'autolycus-mj[sweep]' (dask and distributed)") from exc
    if cluster == "local":
        n = workers if workers is not None else max(1, os.cpu_count() or 1)
        if n < 1:
            raise ValueError(f"--workers must be >= 1, got {n}")
        with dask.config.set({"distributed.scheduler.allowed-failures": retries + 1}):
            lc = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1", scheduler_port=0,
                              dashboard_address=None, silence_logs=logging.ERROR)
        client = Client(lc)

        def close() -> None:
            client.close()
            lc.close()

        return client, close
    if "://" not in cluster and ":" not in cluster:
        raise ValueError(f"--cluster {cluster!r}: expected 'local', 'serial' or a scheduler address tcp://HOST:PORT")
    try:
        client = Client(cluster, timeout=30)
    except OSError as exc:
        raise RuntimeError(f"--cluster {cluster}: cannot reach the Dask scheduler: {exc}") from exc
    return client, client.close


def _describe(exc: BaseException) -> str:
    name = type(exc).__name__
    if name == "KilledWorker":
        return f"KilledWorker: the task's worker died on every allowed attempt ({exc})"
    return f"{name}: {exc}"


def run_tasks(
    folder: SweepFolder,
    tasks: Sequence[Task],
    kept: Mapping[str, dict[str, Any]],
    *,
    cluster: str = "local",
    workers: int | None = None,
    retries: int = 1,
    label: str = "",
    progress: bool = True,
    on_record: Callable[[dict[str, Any]], None] | None = None,
) -> list[dict[str, Any]]:
    """Run the tasks not in ``kept``; write every record as it finishes; return all records in task order."""
    records: dict[str, dict[str, Any]] = dict(kept)
    todo = [t for t in tasks if t.id not in kept]
    bar = Progress(label, len(tasks), len(kept), enabled=progress)
    bar.update(force=True)

    def finish(rec: dict[str, Any]) -> None:
        records[rec["id"]] = rec
        if rec["status"] == "ok":
            bar.done += 1
        else:
            bar.failed += 1
        if on_record is not None:
            on_record(rec)

    try:
        if cluster == "serial":
            for t in todo:
                bar.running = 1
                bar.update()
                try:
                    out = execute(t.fn, t.worker_payload())
                except Exception as exc:  # noqa: BLE001 - reported in the record, like a failed Dask task
                    finish(folder.write_failure(t, _describe(exc), traceback.format_exc()))
                else:
                    finish(folder.write_result(t, out))
                bar.running = 0
                bar.update()
        elif todo:
            _run_dask(folder, todo, cluster, workers, retries, bar, finish)
    finally:
        bar.update(force=True)
        bar.close()
    return [records[t.id] for t in tasks if t.id in records]


def _run_dask(folder: SweepFolder, todo: Sequence[Task], cluster: str, workers: int | None, retries: int,
              bar: Progress, finish: Callable[[dict[str, Any]], None]) -> None:
    from distributed import wait

    client, close = open_client(cluster, workers, retries)
    tag = uuid.uuid4().hex[:8]
    futures: dict[Any, Task] = {}
    try:
        for t in todo:
            f = client.submit(execute, t.fn, t.worker_payload(), key=f"autolycus-sweep-{t.id}-{tag}", retries=retries,
                              pure=False)
            futures[f] = t
        keys = {f.key for f in futures}
        pending = set(futures)
        while pending:
            try:
                done, pending_left = wait(list(pending), timeout=0.5, return_when="FIRST_COMPLETED")
                pending = set(pending_left)
            except TimeoutError:
                done = set()
            for f in done:
                t = futures[f]
                if f.status == "finished":
                    try:
                        out = f.result()
                    except Exception as lost:  # noqa: BLE001 - lost between status and result
                        finish(folder.write_failure(t, _describe(lost)))
                    else:
                        finish(folder.write_result(t, out))
                else:
                    err = f.exception() if f.status == "error" else None
                    tb = ""
                    if err is not None:
                        tb = "".join(traceback.format_exception(type(err), err, f.traceback()))
                    finish(folder.write_failure(t, _describe(err) if err else f"task {f.status}", tb))
                f.release()
            try:
                bar.running = sum(1 for ks in client.processing().values() for k in ks if k in keys)
            except Exception:  # noqa: BLE001 - the count is informational
                bar.running = 0
            bar.update()
    finally:
        for f in futures:
            if not f.done():
                f.cancel()
        close()
