"""Warm local workers: the sweep's tasks on this machine without a fresh interpreter per task.

A ``submitit_local`` job is a new Python process that imports torch, transformers and the
suite before it does any work: ~5 s on a quiet core, ~12 s on a busy one, paid by each of the
~75 stages of the smoke sweep. With ``warm=true`` (the sweep's default for ``submitit_local``)
the sweep instead keeps one long-lived worker process per task slot (spawned, so nothing of
the sweep's own state is inherited), each importing the stack once, and sends it the same
:class:`g2p.sweep.StageTask` calls it would have submitted. What a task writes is the same:
its record names ``launcher: local`` and a job id ``warm-{sweep pid}-{n}``; its stdout and
stderr (file descriptors 1 and 2, so C-level output and logging too) go to
``{runs}/submitit/warm/{job id}.log``, which a failure's reason points to.

A killed sweep takes its workers with it (they are its children, in its process group); a
worker that dies (out of memory, a segfault) fails the tasks it and the pool held, which the
sweep reports, and a rerun resumes them like any failed job. ``warm=false`` or SLURM: one
submitit job per task, as before.
"""
from __future__ import annotations

import importlib
import itertools
import multiprocessing
import os
import sys
from concurrent.futures import Future, ProcessPoolExecutor
from dataclasses import dataclass
from multiprocessing import get_context
from pathlib import Path

from g2p.provenance import WARM_JOB_ENV


def _preload(modules: tuple[str, ...]) -> None:
    """A worker's start: the imports every task would pay (named by the caller: the stages'
    entry modules sit above this one). A spawned process inherits ``spawn`` as its start
    method; the tasks' own workers (training's DataLoader) expect the platform's ``fork``."""
    multiprocessing.set_start_method("fork", force=True)
    for name in modules:
        importlib.import_module(name)


def _run(fn, args: tuple, job_id: str, log: str):
    """One task in a warm worker, its output in its own log file."""
    os.environ[WARM_JOB_ENV] = job_id
    saved = [os.dup(1), os.dup(2)]
    with open(log, "ab", buffering=0) as f:
        os.dup2(f.fileno(), 1), os.dup2(f.fileno(), 2)
        try:
            return fn(*args)
        finally:
            sys.stdout.flush(), sys.stderr.flush()
            os.dup2(saved[0], 1), os.dup2(saved[1], 2)
            for fd in saved:
                os.close(fd)
            os.environ.pop(WARM_JOB_ENV, None)


@dataclass
class _Paths:
    stderr: Path


class WarmJob:
    """A task sent to a warm worker, shaped like a submitit job (``done``, ``result``, ``job_id``, ``paths``)."""

    def __init__(self, future: Future, job_id: str, log: Path) -> None:
        self.future, self.job_id, self.paths = future, job_id, _Paths(log)

    def done(self) -> bool:
        return self.future.done()

    def result(self):
        return self.future.result()


class WarmPool:
    """``workers`` long-lived processes that run the sweep's tasks (an executor for
    :func:`g2p.sweep.run`), each having imported ``preload`` once."""

    def __init__(self, workers: int, folder: str | Path, preload: tuple[str, ...] = ()) -> None:
        self.folder = Path(folder) / "warm"
        self.folder.mkdir(parents=True, exist_ok=True)
        self.pool = ProcessPoolExecutor(max(workers, 1), mp_context=get_context("spawn"), initializer=_preload,
                                        initargs=(tuple(preload),))
        self.count = itertools.count()

    def update_parameters(self, **_) -> None:
        """submitit's job name and resources: nothing to set for a local worker."""

    def map_array(self, fn, *iterables) -> list[WarmJob]:
        jobs = []
        for args in zip(*iterables):
            job_id = f"warm-{os.getpid()}-{next(self.count)}"
            log = self.folder / f"{job_id}.log"
            jobs.append(WarmJob(self.pool.submit(_run, fn, args, job_id, str(log)), job_id, log))
        return jobs

    def shutdown(self) -> None:
        self.pool.shutdown(wait=True, cancel_futures=True)
