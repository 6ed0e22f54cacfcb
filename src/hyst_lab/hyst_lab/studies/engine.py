"""
The batch engine of the studies: many closed-loop runs, here on all cores or on a Dask cluster.

:func:`evaluate` runs configurations in chunks, each chunk one call of the compiled batch
kernel (:func:`hyst_lab.offline.fastsim.simulate_batch_metrics`:
:func:`~hyst_lab.offline.fastsim.simulate_batch` keeping only what the metrics need, parallel
over the cores), either here or on a Dask distributed cluster (one chunk per task), and
returns the metrics of ``hyst sim --json`` for every run, in order. Each run's numbers do not
depend on the chunking nor on where the chunk ran. :func:`progress_bar` draws the runs done.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
import math
import os
from typing import Any

from hyst_lab.offline.metrics import compute_metrics, RunData
from hyst_lab.offline.params import RunConfig
from hyst_node_common.paramspec import ConfigError

# How long to wait for a Dask scheduler to answer, and for it to have a worker.
DASK_CONNECT_TIMEOUT_S = 20.0
DASK_WORKER_TIMEOUT_S = 60.0

Metrics = dict[str, Any]
Progress = Callable[[int], None]


def check_t_end(t_end_s: float) -> float:
    """Return the run length ``t_end_s`` if finite and positive; else raise ConfigError."""
    if not (math.isfinite(t_end_s) and t_end_s > 0.0):
        raise ConfigError(f'--t-end must be a finite positive number of seconds, got {t_end_s}')
    return t_end_s


def warm_up() -> float:
    """Compile or load the batch kernel here; return the seconds it took."""
    from hyst_lab.offline.fastsim import warm_up as kernel_warm_up

    return float(kernel_warm_up())


def run_metrics(cfg: RunConfig, run: RunData, t_end_s: float) -> Metrics:
    """Return the metrics of ``hyst sim --json`` for one run (with ``note`` if it stopped)."""
    metrics = compute_metrics(run, cfg.experiment.window_s, cfg.experiment.signal_bound, t_end_s)
    metrics['note'] = run.note
    return metrics


def run_chunk(cfgs: Sequence[RunConfig], t_end_s: float) -> list[Metrics]:
    """
    Return the metrics of one chunk, run as one batch call (also a Dask task on a worker).

    Uses :func:`hyst_lab.offline.fastsim.simulate_batch_metrics` (the batch kernel keeping only
    what the metrics need, so long runs of big chunks fit in memory); each entry equals
    :func:`run_metrics` of the member's single run.
    """
    from hyst_lab.offline.fastsim import simulate_batch_metrics

    out = simulate_batch_metrics(list(cfgs), t_end_s)
    for m in out:
        m.setdefault('note', '')
    return out


def chunk_bounds(n: int, chunk_size: int) -> list[tuple[int, int]]:
    """Return ``[(start, stop), ...]`` covering ``range(n)`` in chunks of ``chunk_size``."""
    if chunk_size < 1:
        raise ConfigError(f'chunk size must be at least 1, got {chunk_size}')
    return [(i, min(i + chunk_size, n)) for i in range(0, n, chunk_size)]


def default_chunk_size(n_runs: int, n_slots: int) -> int:
    """Return a chunk size giving each of ``n_slots`` parallel slots several chunks."""
    return max(1, min(64, math.ceil(n_runs / (4 * max(n_slots, 1)))))


def evaluate(
    cfgs: Sequence[RunConfig],
    t_end_s: float,
    *,
    chunk_size: int | None = None,
    scheduler: str | Any | None = None,
    progress: Progress | None = None,
) -> list[Metrics]:
    """
    Return the metrics of every configuration, in order.

    :param t_end_s: run length of every run.
    :param chunk_size: runs per batch call (default: from the number of cores or workers).
    :param scheduler: address of a Dask distributed scheduler, or a client of one
        (:func:`dask_client`); None runs here, all cores.
    :param progress: called with the number of runs finished since its last call.
    """
    check_t_end(t_end_s)
    if not cfgs:
        return []
    if scheduler is not None:
        return _evaluate_dask(cfgs, t_end_s, scheduler, chunk_size, progress)
    size = chunk_size or max(8 * (os.cpu_count() or 1), 16)
    out: list[Metrics] = []
    for start, stop in chunk_bounds(len(cfgs), size):
        out.extend(run_chunk(cfgs[start:stop], t_end_s))
        if progress is not None:
            progress(stop - start)
    return out


@contextmanager
def dask_client(address: str) -> Iterator[Any]:
    """
    Yield a ``distributed.Client`` of the scheduler at ``address`` with a worker; close it.

    Pass it as ``scheduler`` to :func:`evaluate` to reuse one connection for many calls.
    :raises ConfigError: if the scheduler does not answer or has no worker.
    """
    import distributed

    dd: Any = distributed  # its API is only partly typed
    try:
        client = dd.Client(address, timeout=f'{DASK_CONNECT_TIMEOUT_S}s', set_as_default=False)
    except (OSError, TimeoutError, ValueError) as exc:
        raise ConfigError(f'cannot connect to the Dask scheduler {address}: {exc}') from None
    with client:
        try:
            client.wait_for_workers(1, timeout=DASK_WORKER_TIMEOUT_S)
        except (OSError, TimeoutError) as exc:
            raise ConfigError(f'the Dask scheduler {address} has no workers: {exc}') from None
        yield client


def _evaluate_dask(
    cfgs: Sequence[RunConfig],
    t_end_s: float,
    scheduler: Any,
    chunk_size: int | None,
    progress: Progress | None,
) -> list[Metrics]:
    """Run the chunks as tasks on a Dask cluster (address or client); gather them in order."""
    if isinstance(scheduler, str):
        with dask_client(scheduler) as client:
            return _evaluate_dask(cfgs, t_end_s, client, chunk_size, progress)
    import distributed

    dd: Any = distributed
    client = scheduler
    slots = sum(client.nthreads().values()) or 1
    size = chunk_size or default_chunk_size(len(cfgs), slots)
    bounds = chunk_bounds(len(cfgs), size)
    futures = [client.submit(run_chunk, list(cfgs[a:b]), t_end_s, pure=False) for a, b in bounds]
    sizes = {f.key: b - a for f, (a, b) in zip(futures, bounds)}
    for fut in dd.as_completed(futures, loop=client.loop):
        if progress is not None:
            progress(sizes[fut.key])
    results: list[list[Metrics]] = client.gather(futures)
    return [m for chunk in results for m in chunk]


@contextmanager
def progress_bar(total: int, desc: str, enabled: bool = True) -> Iterator[Progress]:
    """Yield a progress callback drawing a tqdm bar on stderr (a no-op if not ``enabled``)."""
    if not enabled:
        yield lambda n: None
        return
    import sys

    from tqdm import tqdm

    bar = tqdm(
        total=total, desc=desc, unit='run', file=sys.stderr, dynamic_ncols=True, mininterval=0.5
    )
    try:
        yield lambda n: bar.update(n)
    finally:
        bar.close()
