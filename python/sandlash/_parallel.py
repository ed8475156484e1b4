"""Runs independent jobs on a thread pool (the core releases the GIL) or on a given
executor (a Dask cluster's, for instance), with progress, returning results in job
order so that nothing depends on the number of workers or where they run."""

from __future__ import annotations

import concurrent.futures
from typing import Callable, Optional, Sequence, TypeVar

T = TypeVar("T")
R = TypeVar("R")


def run_ordered(fn: Callable[[T], R], jobs: Sequence[T], workers: int = 2,
                progress: Optional[Callable[[int, int], None]] = None,
                executor: Optional[concurrent.futures.Executor] = None) -> list[R]:
    """``[fn(job) for job in jobs]``, computed by ``workers`` threads, or by
    ``executor`` when one is given; ``progress(done, total)`` is called in the calling
    thread after each job.

    With an executor whose workers are other processes (``distributed.Client.
    get_executor()``), ``fn`` and the jobs are pickled to them (cloudpickle takes
    closures) and the results pickled back; ``workers`` is then not used, and the
    executor is left open (it is the caller's). A failed or interrupted job cancels
    the jobs not yet finished.
    """
    total = len(jobs)
    results: list = [None] * total
    if executor is not None:
        futures = {executor.submit(fn, job): i for i, job in enumerate(jobs)}
        try:
            for done, fut in enumerate(concurrent.futures.as_completed(futures), start=1):
                results[futures[fut]] = fut.result()
                if progress is not None:
                    progress(done, total)
        except BaseException:
            for fut in futures:
                fut.cancel()
            raise
        return results
    if workers <= 1 or total <= 1:
        for i, job in enumerate(jobs):
            results[i] = fn(job)
            if progress is not None:
                progress(i + 1, total)
        return results
    pool = concurrent.futures.ThreadPoolExecutor(max_workers=workers)
    try:
        futures = {pool.submit(fn, job): i for i, job in enumerate(jobs)}
        for done, fut in enumerate(concurrent.futures.as_completed(futures), start=1):
            results[futures[fut]] = fut.result()
            if progress is not None:
                progress(done, total)
    except BaseException:
        # a failed (or interrupted) job: drop the queued ones instead of running them all
        pool.shutdown(wait=True, cancel_futures=True)
        raise
    pool.shutdown(wait=True)
    return results
