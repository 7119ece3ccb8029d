"""Run the perches of a sweep: in a local process pool, or on a Dask ``distributed`` cluster.

Both paths run the same pure function on the same chunks of scenarios (:func:`run_chunk`), so the
outcome of a perch depends only on its scenario (and seed), never on where it ran. Results come back
in index order. ``progress(done, total)`` is called as chunks finish.

    results = run_sweep(scenarios, workers=2)                      # concurrent.futures, local cores
    results = run_sweep(scenarios, cluster="tcp://10.0.0.5:8786")  # dask.distributed.Client(address)

The cluster's workers need this package installed (``pip install sparo-mission[cluster]``).
"""

from __future__ import annotations

import os
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Callable, Sequence

from sparo_sim.envelope.perch import PerchConfig, Scenario, run_perch

Progress = Callable[[int, int], None]


def run_chunk(chunk: Sequence[dict], config: dict | None = None) -> list[dict]:
    """Fly a list of scenarios (as dicts, so any transport can carry them); results as dicts."""
    cfg = PerchConfig(**config) if config else PerchConfig()
    out = []
    for d in chunk:
        t0 = time.perf_counter()
        r = run_perch(Scenario.from_dict(d), cfg)
        r["cpu_s"] = round(time.perf_counter() - t0, 4)
        out.append(r)
    return out


def chunks(scenarios: Sequence[Scenario], size: int) -> list[list[dict]]:
    items = [s.to_dict() for s in scenarios]
    return [items[i:i + size] for i in range(0, len(items), size)]


def default_workers() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def _config_dict(config: PerchConfig | None) -> dict | None:
    if config is None:
        return None
    from dataclasses import asdict

    return asdict(config)


def run_sweep(scenarios: Sequence[Scenario], config: PerchConfig | None = None, *, workers: int | None = None,
              cluster: str | None = None, chunk_size: int = 8, progress: Progress | None = None) -> list[dict]:
    """All perches, results sorted by scenario index. ``workers`` = local processes (default: the
    cores this process may use; 1 runs in this process); ``cluster`` = a Dask scheduler address."""
    parts = chunks(scenarios, max(1, chunk_size))
    cfg = _config_dict(config)
    total = len(scenarios)
    done = 0
    results: list[dict] = []
    if progress:
        progress(0, total)
    if cluster:
        results = _run_dask(cluster, parts, cfg, total, progress)
    elif (workers or default_workers()) <= 1:
        for part in parts:
            results += run_chunk(part, cfg)
            done += len(part)
            if progress:
                progress(done, total)
    else:
        with ProcessPoolExecutor(max_workers=workers or default_workers()) as pool:
            futures = [pool.submit(run_chunk, part, cfg) for part in parts]
            for fut in as_completed(futures):
                rs = fut.result()
                results += rs
                done += len(rs)
                if progress:
                    progress(done, total)
    results.sort(key=lambda r: r["index"])
    return results


def _run_dask(address: str, parts, cfg, total: int, progress: Progress | None) -> list[dict]:
    try:
        from distributed import Client, as_completed as dask_completed
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise RuntimeError("--cluster needs Dask distributed: pip install 'sparo-mission[cluster]'") from exc
    results: list[dict] = []
    done = 0
    with Client(address, timeout="15s") as client:
        # pure=False: every chunk runs, even if two were equal; keys stay unique per sweep
        futures = client.map(run_chunk, parts, config=cfg, pure=False)
        for fut in dask_completed(futures):
            rs = fut.result()
            results += rs
            done += len(rs)
            if progress:
                progress(done, total)
    return results
