"""Where batch tasks run: in this process, a local process pool, or a Dask cluster.

Every engine runs the same task function on the same small arguments (paths and options, never
scans) and hands back ``(index, result)`` pairs as tasks finish; the caller puts them in order.
A task reads its one scan, works on it and returns small results, so memory holds one scan per
running task, not the study.

* ``"local"`` (the default): a :class:`concurrent.futures.ProcessPoolExecutor` of ``workers``
  processes (default: the cores this process may use), started with ``spawn``. Each worker gets
  ``RAYON_NUM_THREADS`` (and the BLAS/OpenMP thread variables) set to ``threads`` (default 1)
  *before* it imports faceexpr, so N workers use N cores instead of N x cores threads fighting
  for them.
* ``"serial"``: the tasks one after the other in this process (for debugging, and the
  reference the other engines are compared with).
* a ``dask.distributed.Client``, or a scheduler address (``"tcp://host:8786"``; a client is
  opened and closed for the batch): one Dask task per scan. The workers' thread counts are the
  cluster's own: start them with ``RAYON_NUM_THREADS=1`` and ``--nthreads`` equal to their cores
  for the same behaviour as the local pool (the results do not depend on it: faceexpr's kernels
  give the same bits for any thread count).
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from typing import Any

__all__ = ["run_tasks", "engine_name", "THREAD_VARIABLES", "default_workers"]

#: Environment variables set in each local worker to its thread count.
THREAD_VARIABLES = (
    "RAYON_NUM_THREADS",
    "OMP_NUM_THREADS",
    "OPENBLAS_NUM_THREADS",
    "MKL_NUM_THREADS",
)


def default_workers() -> int:
    """The cores this process may run on (its CPU affinity), at least 1."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not on Linux
        return max(1, os.cpu_count() or 1)


def engine_name(engine: Any) -> str:
    """``"serial"``, ``"local"`` or ``"dask"`` for an ``engine`` argument (checked)."""
    if engine is None or engine == "local":
        return "local"
    if engine == "serial":
        return "serial"
    if isinstance(engine, str) or _is_client(engine):
        return "dask"
    raise TypeError(
        "engine must be 'local', 'serial', a dask.distributed.Client or a scheduler address, "
        f"got {type(engine).__name__}"
    )


def _is_client(engine: Any) -> bool:
    try:
        from distributed import Client
    except ImportError:
        return False
    return isinstance(engine, Client)


@contextlib.contextmanager
def _thread_environment(threads: int) -> Iterator[None]:
    # spawned children copy os.environ when they start: set it for the life of the pool, then
    # put the parent's back (the parent's own rayon pool, if already built, is not affected)
    saved = {k: os.environ.get(k) for k in THREAD_VARIABLES}
    os.environ.update({k: str(threads) for k in THREAD_VARIABLES})
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _set_threads(
    threads: int,
) -> None:  # pool initializer: the same, in case of another start method
    os.environ.update({k: str(threads) for k in THREAD_VARIABLES})


def run_tasks(
    fn: Callable[[Any], Any],
    args: Sequence[Any],
    *,
    engine: Any = None,
    workers: int | None = None,
    threads: int = 1,
) -> Iterator[tuple[int, Any]]:
    """Run ``fn(a)`` for every ``a`` in ``args``; yield ``(index, result)`` as tasks finish.

    ``fn`` must be a module-level function (it is pickled to the workers). An exception a task
    raises is raised here (tasks report expected failures in their results instead).

    Raises
    ------
    ValueError
        ``workers`` or ``threads`` below 1.
    TypeError
        An ``engine`` of the wrong kind.
    ImportError
        A Dask engine without ``dask[distributed]`` (``pip install 'faceexpr[batch]'``).
    """
    name = engine_name(engine)
    if workers is not None and (
        isinstance(workers, bool) or int(workers) != workers or workers < 1
    ):
        raise ValueError(f"workers must be an int >= 1, got {workers!r}")
    if isinstance(threads, bool) or int(threads) != threads or threads < 1:
        raise ValueError(f"threads must be an int >= 1, got {threads!r}")
    if not args:
        return
    if name == "serial":
        for i, a in enumerate(args):
            yield i, fn(a)
    elif name == "local":
        yield from _run_local(fn, args, workers or default_workers(), int(threads))
    else:
        yield from _run_dask(fn, args, engine)


def _run_local(
    fn: Callable[[Any], Any], args: Sequence[Any], workers: int, threads: int
) -> Iterator[tuple[int, Any]]:
    ctx = multiprocessing.get_context("spawn")
    workers = min(workers, len(args))
    with _thread_environment(threads):
        pool = ProcessPoolExecutor(
            max_workers=workers, mp_context=ctx, initializer=_set_threads, initargs=(threads,)
        )
    with pool:
        # keep 2 tasks per worker queued, not all of them: an interrupted batch stops soon
        pending: dict[Any, int] = {}
        it = iter(enumerate(args))
        with _thread_environment(threads):  # workers start on demand, on submit
            for i, a in it:
                pending[pool.submit(fn, a)] = i
                if len(pending) >= 2 * workers:
                    break
        while pending:
            done, _ = wait(pending, return_when=FIRST_COMPLETED)
            for f in sorted(done, key=lambda f: pending[f]):
                i = pending.pop(f)
                yield i, f.result()
                nxt = next(it, None)
                if nxt is not None:
                    with _thread_environment(threads):
                        pending[pool.submit(fn, nxt[1])] = nxt[0]


def _run_dask(
    fn: Callable[[Any], Any], args: Sequence[Any], engine: Any
) -> Iterator[tuple[int, Any]]:
    try:
        from distributed import Client, as_completed
    except ImportError as e:
        raise ImportError(
            "the Dask engine needs dask[distributed]: pip install 'faceexpr[batch]'"
        ) from e
    own = isinstance(engine, str)
    client = Client(engine) if own else engine
    try:
        futures = client.map(fn, list(args), pure=False)
        index = {f.key: i for i, f in enumerate(futures)}
        for fut in as_completed(futures):
            i = index[fut.key]
            res = fut.result()
            fut.release()  # the result leaves the cluster's memory once we hold it
            yield i, res
    finally:
        if own:
            client.close()
