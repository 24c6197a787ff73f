"""Where episodes run: engine (batched or scalar) and executor (process pool or a Dask cluster).

* ``--engine batch|scalar``: :func:`balancebot_tuner.batch_episode.run_batch` (default; same
  trajectories to 1e-9, many times faster) or one ``run_episode`` per job. A scenario with a
  drive profile (issue #13) always runs scalar (the batched plant has no yaw): by default with a
  note on stderr (:func:`engine_for`), an explicit ``--engine batch`` is an error.
* ``--executor process|dask``, ``--workers N``, ``--scheduler ADDRESS``: a local
  ``ProcessPoolExecutor`` (``--workers 1``: in this process), or Dask: ``--scheduler
  tcp://host:8786`` connects to a running cluster, without it a ``distributed.LocalCluster``
  with ``N`` single-threaded worker processes bound to 127.0.0.1 (dashboard on 127.0.0.1 too,
  random port) is started and shut down with the run. Both are ``concurrent.futures.Executor``
  objects to the callers (Dask through ``Client.get_executor()``), so the evaluation engine,
  its journal and resume are the same for both.

Results never depend on the executor or the number of workers: every episode is a pure function
of its job (seeded noise, controller rng), results are placed by index (tested). A Dask worker
imports the project's packages itself (only the job descriptions, i.e. scenarios, names, options
and seeds, and the module-level task functions are pickled and shipped); :func:`open_executor`
refuses a cluster whose workers run other code (their ``code_fingerprint`` differs).
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import os
import sys
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import Executor, Future, ProcessPoolExecutor, as_completed
from typing import Any

ENGINES = ('batch', 'scalar')
EXECUTORS = ('process', 'dask')
DEFAULT_ENGINE = 'batch'


class ExecutorError(ValueError):
    """Invalid engine/executor choice, or a cluster running other code; names it."""


class _EngineAction(argparse.Action):
    """Stores ``--engine`` and records that it was given (``engine_explicit``)."""

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace,
                 values: Any, option_string: str | None = None) -> None:
        del parser, option_string
        setattr(namespace, self.dest, values)
        namespace.engine_explicit = True


def add_executor_arguments(parser: argparse.ArgumentParser, *, workers: bool = True,
                           default_workers: int | None = None) -> None:
    """Add ``--engine``, ``--executor``, ``--scheduler`` (and ``--workers`` unless present)."""
    parser.add_argument('--engine', choices=ENGINES, default=DEFAULT_ENGINE,
                        action=_EngineAction,
                        help='batch: episodes stepped together as arrays (default, same '
                        'results; drive scenarios run scalar); scalar: one episode at a time')
    parser.set_defaults(engine_explicit=False)
    parser.add_argument('--executor', choices=EXECUTORS, default='process',
                        help='process: local process pool (default); dask: a Dask cluster')
    parser.add_argument('--scheduler', default=None, metavar='ADDRESS',
                        help='Dask scheduler address (e.g. tcp://10.0.0.5:8786); default: a '
                        'LocalCluster on 127.0.0.1 with --workers workers')
    if workers:
        parser.add_argument('--workers', type=int, default=default_workers,
                            help='worker processes (default: cpu count)')


def engine_for(engine: str, explicit: bool, scenarios: Sequence[Any], prog: str) -> str:
    """The engine to use for ``scenarios``; drive scenarios need the scalar one (module doc).

    Returns ``engine``: with the default batch engine the drive scenarios' episodes run scalar
    anyway (:func:`balancebot_tuner.batch_episode.run_batch`), and a note says so on stderr; an
    explicit ``--engine batch`` with a drive scenario raises :class:`ExecutorError`.
    """
    from balancebot_tuner.episode import scenario_drives

    driving = [str(getattr(s, 'name', s)) for s in scenarios if scenario_drives(s)]
    if engine != 'batch' or not driving:
        return engine
    if explicit:
        msg = (f'--engine batch: scenario {", ".join(driving)} drives (a drive profile) and the '
               'batched engine has no yaw; use --engine scalar (or leave --engine out)')
        raise ExecutorError(msg)
    print(f'{prog}: note: scenario {", ".join(driving)} drives; its episodes run on the scalar '
          'engine (the batched engine has no yaw)', file=sys.stderr)
    return engine


def check_choice(engine: str, executor: str) -> None:
    """Raise :class:`ExecutorError` for an unknown engine or executor name."""
    if engine not in ENGINES:
        msg = f'engine must be one of {", ".join(ENGINES)}, got {engine!r}'
        raise ExecutorError(msg)
    if executor not in EXECUTORS:
        msg = f'executor must be one of {", ".join(EXECUTORS)}, got {executor!r}'
        raise ExecutorError(msg)


def _worker_fingerprint() -> str:
    from balancebot_tuner.checkpoint import code_fingerprint
    return code_fingerprint()


def _worker_numerics(blas_coretype: str | None) -> list[str]:
    from balancebot_sim.numerics import BLAS_CORETYPE_ENV, math_mismatches
    bad = math_mismatches()
    mine = os.environ.get(BLAS_CORETYPE_ENV)
    if mine != blas_coretype:
        bad.append(f'{BLAS_CORETYPE_ENV}={mine!r} (client {blas_coretype!r})')
    return bad


def check_worker_numerics(results: dict[str, list[str]]) -> None:
    """Refuse workers whose numerics differ from the client's (balancebot_sim.numerics).

    numpy's exp/sin/cos/arctan2 rounding unlike ``math``, or another OpenBLAS core type than the
    client's: their episodes would not reproduce the scalar runner or the client's LQR design,
    so results would depend on which worker ran them.
    """
    bad = {w: names for w, names in results.items() if names}
    if bad:
        msg = (f'Dask workers whose numerics differ from this client: {bad}; start them with '
               "NPY_DISABLE_CPU_FEATURES=X86_V4 and the client's OPENBLAS_CORETYPE in their "
               'environment (tools/ros_env.sh sets both)')
        raise ExecutorError(msg)


@contextlib.contextmanager
def open_executor(kind: str = 'process', workers: int | None = None,
                  scheduler: str | None = None) -> Iterator[Executor | None]:
    """The executor of ``kind`` (module doc); None means run in this process (1 worker)."""
    check_choice(DEFAULT_ENGINE, kind)
    n = workers if workers is not None else (os.cpu_count() or 1)
    if n < 1:
        msg = f'workers must be >= 1, got {n}'
        raise ExecutorError(msg)
    if kind == 'process':
        if scheduler is not None:
            msg = f'--scheduler {scheduler!r} needs --executor dask'
            raise ExecutorError(msg)
        if n == 1:
            yield None
            return
        with ProcessPoolExecutor(max_workers=n) as pool:
            yield pool
        return
    from distributed import Client, LocalCluster

    with contextlib.ExitStack() as stack:
        if scheduler is None:
            cluster = stack.enter_context(LocalCluster(
                host='127.0.0.1', n_workers=n, threads_per_worker=1, processes=True,
                dashboard_address='127.0.0.1:0', silence_logs=logging.ERROR))
            client = stack.enter_context(Client(cluster))
        else:
            client = stack.enter_context(Client(scheduler))
        mine = _worker_fingerprint()
        theirs = client.run(_worker_fingerprint)
        other = {w: fp for w, fp in theirs.items() if fp != mine}
        if other:
            msg = (f'Dask workers run other code than this client (code fingerprint {mine}): '
                   f'{other}; install the same checkout on every worker')
            raise ExecutorError(msg)
        check_worker_numerics(client.run(_worker_numerics,
                                         os.environ.get('OPENBLAS_CORETYPE')))
        yield client.get_executor()


def cluster_workers(executor: Executor | None, default: int) -> int:
    """Number of workers behind ``executor`` (Dask: asks the scheduler), else ``default``."""
    client = getattr(executor, '_client', None)
    if client is not None:
        return max(1, len(client.scheduler_info().get('workers', {})))
    if isinstance(executor, ProcessPoolExecutor):
        return int(executor._max_workers)
    return default


def map_ordered(fn: Callable[[Any, list[Any]], list[Any]], context: Any, items: Sequence[Any],
                executor: Executor | None, n_chunks: int) -> list[Any]:
    """``fn(context, chunk)`` over ``n_chunks`` round-robin chunks of ``items``, in item order.

    ``fn`` must be a module-level function (pickled by reference to the workers).
    """
    items = list(items)
    if not items:
        return []
    if executor is None:
        return fn(context, items)
    n = max(1, min(len(items), n_chunks))
    chunks = [items[i::n] for i in range(n)]
    futures: dict[Future[list[Any]], int] = {executor.submit(fn, context, chunk): i
                                             for i, chunk in enumerate(chunks)}
    results: list[list[Any] | None] = [None] * n
    try:
        for fut in as_completed(futures):
            results[futures[fut]] = fut.result()
    except BaseException:
        for fut in futures:
            fut.cancel()
        raise
    out: list[Any] = [None] * len(items)
    for i, chunk_out in enumerate(results):
        out[i::n] = chunk_out or []
    return out


def run_jobs(engine: str, jobs: Sequence[Any]) -> list[Any]:
    """Trajectories of ``jobs`` (EpisodeJob) with the chosen engine, in order."""
    check_choice(engine, 'process')
    from balancebot_tuner.batch_episode import as_job, run_batch
    from balancebot_tuner.episode import run_episode

    if engine == 'batch':
        return run_batch(jobs)
    out = []
    for job in (as_job(j) for j in jobs):
        out.append(run_episode(job.scenario, job.controller, job.seed,
                               dict(job.controller_options or {}),
                               dict(job.estimator_options or {}),
                               plant_scenario=job.plant_scenario))
    return out


def _reduce_chunk(context: tuple[str, Callable[[Any], Any]], jobs: list[Any]) -> list[Any]:
    """Worker task: run ``jobs`` and return ``reduce(trajectory)`` of each (small results)."""
    engine, reduce = context
    return [reduce(t) for t in run_jobs(engine, jobs)]


def map_episodes(jobs: Sequence[Any], reduce: Callable[[Any], Any], *, engine: str,
                 executor: Executor | None, workers: int) -> list[Any]:
    """``reduce(trajectory)`` of every job, in order, run on ``executor`` (None: here).

    ``reduce`` is applied in the worker (module-level function or ``functools.partial`` of
    one), so only its small result travels back.
    """
    n_chunks = cluster_workers(executor, workers)
    return map_ordered(_reduce_chunk, (engine, reduce), jobs, executor, n_chunks)
