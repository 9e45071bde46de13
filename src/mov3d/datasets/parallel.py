"""Work spread over spawned processes that survives a worker dying in native code (synth, preprocess)."""

from __future__ import annotations

from mov3d.errors import MovError

# how many times run_parallel starts a new pool after a worker died
MAX_RESTARTS = 3


def _die_with_parent(parent: int) -> None:
    """Worker initializer: the worker ends when the process that started it does, however that ended. A
    ``kill`` of ``mov3d synth`` (SIGTERM; Ctrl-C reaches the whole process group, a kill only the parent)
    had left its workers alive, idle and holding memory, adopted by init. On Linux the kernel sends the
    worker SIGTERM when its parent dies (``prctl(PR_SET_PDEATHSIG)``); a parent already gone before that
    call is seen from ``getppid``. Elsewhere nothing changes."""
    import os
    import signal
    import sys

    if not sys.platform.startswith("linux"):
        return
    try:
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGTERM))  # 1: PR_SET_PDEATHSIG
    except (OSError, AttributeError):  # pragma: no cover - a libc without prctl
        return
    if os.getppid() != parent:
        os._exit(1)


def run_parallel(func, jobs: list, workers: int, on_result, *, made=None, max_restarts: int = MAX_RESTARTS) -> int:
    """``func(job)`` for every job on ``workers`` spawned processes, ``on_result(result)`` in this process as
    each finishes (in any order); returns how many times a worker died (each time, its pool is given up).

    A worker can die without a Python error (a crash in native code: an llvmpipe segfault was seen generating
    scenes); ``multiprocessing.Pool`` then waits forever for the job it took with it. Here the pool reports it
    (``BrokenProcessPool``) and the jobs not finished — those whose result did not arrive, less those whose
    output ``made(job)`` says is already there — go to a new pool, at most ``max_restarts`` times; then
    MovError. A job's own exception is raised as it is, after the jobs not yet started are cancelled.
    ``func`` and the jobs must be picklable (a module-level function). Workers end with this process
    (:func:`_die_with_parent`), also when it is killed."""
    import multiprocessing as mp
    import os
    from concurrent.futures import ProcessPoolExecutor, as_completed
    from concurrent.futures.process import BrokenProcessPool

    pending = list(jobs)
    deaths = 0
    while pending:
        pool = ProcessPoolExecutor(min(workers, len(pending)), mp_context=mp.get_context("spawn"),
                                   initializer=_die_with_parent, initargs=(os.getpid(),))
        futures = {pool.submit(func, job): k for k, job in enumerate(pending)}
        done: set[int] = set()
        try:
            for future in as_completed(futures):
                result = future.result()  # a job's own error, or BrokenProcessPool
                done.add(futures[future])
                on_result(result)
        except BrokenProcessPool:
            deaths += 1
            for future, k in futures.items():  # results that had arrived before the break
                if k not in done and future.done() and not future.cancelled() and future.exception() is None:
                    done.add(k)
                    on_result(future.result())
        except BaseException:
            pool.shutdown(wait=False, cancel_futures=True)
            raise
        pool.shutdown(wait=True, cancel_futures=True)
        pending = [job for k, job in enumerate(pending) if k not in done and not (made and made(job))]
        if pending and deaths > max_restarts:
            raise MovError(f"a worker process died {deaths} times (a crash in native code, not a Python "
                           f"error); {len(pending)} samples were not made. Rerun the same command to continue, "
                           "or with --workers 1 to see where it fails")
    return deaths
