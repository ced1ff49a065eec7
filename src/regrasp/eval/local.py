"""The local backend: trials in a pool of spawned worker processes (one worker: in this process).

At most ``workers`` trials are in flight at a time, so that when a worker dies (a segfault in a native
library, the OOM killer) the suspects are those few: each is then rerun alone in a fresh one-worker
pool, up to ``max_retries`` times, which tells the trial that kills its worker from the bystanders
that died with the pool. A trial that still kills its worker is recorded as failure reason "error".
"""

from __future__ import annotations

import logging
import multiprocessing
import os
import signal
from collections import deque
from collections.abc import Generator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool

from regrasp.episode.outcome import TrialOutcome
from regrasp.eval.job import Job
from regrasp.eval.trialfn import error_outcome, run_one

__all__ = ["run_local"]

_log = logging.getLogger(__name__)
#: Thread-pool variables set to 1 in each worker: W workers on W cores, not W x cores threads.
_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def _init_worker() -> None:
    # Runs before the worker imports numpy or torch (this module and trialfn import neither).
    for name in _THREAD_VARS:
        os.environ.setdefault(name, "1")
    # Ctrl-C reaches the whole process group: the parent alone handles it (and stops the workers), so
    # that the terminal shows one line, not a traceback per worker.
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _pool(workers: int) -> ProcessPoolExecutor:
    return ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn"),
                               initializer=_init_worker)


def _stop(pool: ProcessPoolExecutor) -> None:
    """Shut ``pool`` down without waiting for running trials (Ctrl-C, or the caller stopped early)."""
    known = getattr(pool, "_processes", None)  # private, but the only handle on the workers before 3.14
    processes = list(known.values()) if isinstance(known, dict) else []
    pool.shutdown(wait=False, cancel_futures=True)
    for process in processes:
        if process.is_alive():
            process.terminate()
    _forget_manager(pool)


def _forget_manager(pool: ProcessPoolExecutor) -> None:
    """Let the pool's manager thread finish and drop it from the interpreter's exit hook.

    Python 3.11's exit hook wakes every pool's manager through a pipe that the manager closes when its
    workers were terminated; after a Ctrl-C that raced into "OSError: Bad file descriptor" tracebacks at
    exit (the test of Ctrl-C and resume failed on it once in two CI runs). Private names, hence the guards.
    """
    import concurrent.futures.process as cfp

    thread = getattr(pool, "_executor_manager_thread", None)
    if thread is None:
        return
    thread.join(timeout=10.0)
    if thread.is_alive():
        return  # still working: leave it to the exit hook
    wakeups = getattr(cfp, "_threads_wakeups", None)  # a WeakKeyDictionary: thread -> its wakeup pipe
    if wakeups is not None and hasattr(wakeups, "pop"):
        wakeups.pop(thread, None)


def _isolated(job: Job, fn_path: str, max_retries: int) -> TrialOutcome:
    """Run ``job`` alone in fresh one-worker pools until its worker survives or the retries are spent."""
    for attempt in range(max_retries + 1):
        pool = _pool(1)
        try:
            result = pool.submit(run_one, fn_path, job.spec.to_json(), job.out_dir).result()
        except BrokenProcessPool:
            _log.warning("trial %s: its worker died (attempt %d of %d)", job.spec.key, attempt + 1, max_retries + 1)
            pool.shutdown(wait=True)
            continue
        except BaseException:
            _stop(pool)
            raise
        pool.shutdown(wait=True)
        return TrialOutcome.from_json(result)
    return error_outcome(job.spec, f"the worker process died in each of {max_retries + 1} attempts")


def run_local(
    jobs: Sequence[Job], *, fn_path: str, workers: int, max_retries: int
) -> Generator[TrialOutcome, None, None]:
    """Yield the outcome of every job as it finishes (in completion order)."""
    if workers == 1:
        for job in jobs:
            yield TrialOutcome.from_json(run_one(fn_path, job.spec.to_json(), job.out_dir))
        return
    queue = deque(jobs)
    while queue:
        suspects: list[Job] = []
        pool = _pool(min(workers, len(queue)))
        inflight: dict[Future, Job] = {}
        clean = False
        try:
            while (queue or inflight) and not suspects:
                while queue and len(inflight) < workers:
                    job = queue.popleft()
                    inflight[pool.submit(run_one, fn_path, job.spec.to_json(), job.out_dir)] = job
                done, _ = wait(inflight, return_when=FIRST_COMPLETED)
                for future in done:
                    job = inflight.pop(future)
                    try:
                        result = future.result()
                    except BrokenProcessPool:
                        suspects.append(job)
                        continue
                    yield TrialOutcome.from_json(result)
            clean = True
        finally:
            if clean:
                pool.shutdown(wait=True)
            else:
                _stop(pool)
        if suspects:
            wait(inflight)  # a broken pool fails every future it still holds, at once
            for future, job in inflight.items():
                if future.exception() is None:
                    yield TrialOutcome.from_json(future.result())
                else:
                    suspects.append(job)
            _log.warning("a worker process died; rerunning %d trial(s) one at a time", len(suspects))
            for job in suspects:
                yield _isolated(job, fn_path, max_retries)
