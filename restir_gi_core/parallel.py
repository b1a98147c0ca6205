"""Pixel-chunk parallelism for the frame stages.

numpy releases the GIL inside its loops, so a stage run over contiguous pixel ranges on two threads
uses both cores for the array work, not only for Embree.  Chunk sizes: one thread works in chunks
small enough that a chunk's arrays stay in cache; several threads split the frame into a multiple of
their number of chunks, as few and as long as the cache allows (fewer, longer numpy calls and fewer
thread switches), and never into a count that leaves a thread idle at the end.  The chunk edges of
each stage follow the cost its chunks took in the previous frame (balanced_bounds), so the threads
reach the stage joins together.  Inside a chunk the tracer runs on the calling thread
(`in_worker`), so the two levels never nest.  Every random number is keyed by pixel (rng.py), so the
image does not depend on the chunking.
"""
from __future__ import annotations

import dataclasses
import threading
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np

CHUNK_PIXELS = 65536              # one thread
THREADED_CHUNK_PIXELS = 131072    # several threads: the largest chunk, in a multiple of threads chunks
MIN_SPLIT_PIXELS = 16384      # smaller frames run as one chunk (thread hand-offs would cost more)
_local = threading.local()
_runners: dict = {}


def in_worker() -> bool:
    """True on a chunk worker thread (the tracer must not fan out again from there)."""
    return getattr(_local, "worker", False)


def chunk_bounds(n: int, chunk: int = CHUNK_PIXELS) -> list[tuple[int, int]]:
    """Contiguous [a, b) ranges of at most `chunk` covering 0..n (one empty range for n = 0)."""
    if n <= 0:
        return [(0, 0)]
    parts = max(1, -(-n // chunk))
    edges = np.linspace(0, n, parts + 1).astype(int)
    return list(zip(edges[:-1].tolist(), edges[1:].tolist()))


class ChunkRunner:
    """Runs fn(a, b) over pixel ranges on a small thread pool and returns the results in order."""

    def __init__(self, threads: int, chunk: int | None = None):
        self.threads = max(1, int(threads))
        self.chunk = chunk or (CHUNK_PIXELS if self.threads == 1 else THREADED_CHUNK_PIXELS)
        self._pool = ThreadPoolExecutor(self.threads) if self.threads > 1 else None
        self._last = {}     # call site -> (n, bounds, seconds per chunk) of its last threaded run

    def bounds(self, n: int, site=None, min_split: int = MIN_SPLIT_PIXELS) -> list[tuple[int, int]]:
        """The chunks of 0..n: at most self.chunk pixels; on several threads, a multiple of the
        thread count of them (one each on mid-sized frames), so no thread idles at the end, and
        balanced by the cost the same call site measured per chunk last time (balanced_bounds).
        min_split: the smallest n split between threads (a stage whose work runs beside itself
        well may split smaller frames than MIN_SPLIT_PIXELS)."""
        if self._pool is None or n < min_split:
            return chunk_bounds(n, self.chunk)
        parts = self.threads * max(1, -(-n // (self.threads * self.chunk)))
        last = self._last.get(site) if site is not None else None
        if last is not None and last[0] == n and len(last[1]) == parts:
            return balanced_bounds(last[1], last[2], self.chunk)
        edges = np.linspace(0, n, parts + 1).astype(int)
        return list(zip(edges[:-1].tolist(), edges[1:].tolist()))

    def map(self, fn, n: int, min_split: int = MIN_SPLIT_PIXELS) -> list:
        site = getattr(fn, "__code__", None)   # the same stage of every frame shares its code object
        bounds = self.bounds(n, site, min_split)
        if self._pool is None or len(bounds) == 1 or in_worker():
            return [fn(a, b) for a, b in bounds]
        seconds = [0.0] * len(bounds)

        def run(i):
            _local.worker = True
            t0 = time.perf_counter()
            try:
                return fn(*bounds[i])
            finally:
                seconds[i] = time.perf_counter() - t0
                _local.worker = False
        out = list(self._pool.map(run, range(len(bounds))))
        if site is not None:
            self._last[site] = (n, bounds, seconds)
        return out

    def close(self):
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None


def balanced_bounds(bounds: list, seconds: list, max_chunk: int, step: float = 0.5) -> list[tuple[int, int]]:
    """Chunk bounds moved towards equal cost, from the seconds each chunk of `bounds` took: cost is
    taken as even within each old chunk, and each inner edge moves `step` of the way to where the
    cumulative cost reaches its share (half steps: one frame's timing noise moves an edge only half
    as far).  The image does not depend on the chunking (tests/test_parallel.py); only the finish
    times of the threads do: halves of a frame can hold very different numbers of path vertices."""
    edges = np.array([a for a, _ in bounds] + [bounds[-1][1]], np.float64)
    cost = np.concatenate([[0.0], np.cumsum(np.maximum(np.asarray(seconds, np.float64), 1e-9))])
    parts = len(bounds)
    target = np.interp(cost[-1] * np.arange(1, parts) / parts, cost, edges)
    inner = edges[1:-1] + step * (target - edges[1:-1])
    new = np.concatenate([[edges[0]], np.rint(inner), [edges[-1]]]).astype(int)
    new = np.maximum.accumulate(new)
    if np.diff(new).max() > max_chunk or np.diff(new).min() <= 0:
        return [tuple(b) for b in bounds]
    return list(zip(new[:-1].tolist(), new[1:].tolist()))


def runner(threads: int) -> ChunkRunner:
    """The process-wide runner for this many threads (its pool lives as long as the process)."""
    r = _runners.get(threads)
    if r is None:
        r = _runners[threads] = ChunkRunner(threads)
    return r


def rows_of(obj, a: int, b: int):
    """Rows a..b-1 of a dataclass of per-pixel arrays (nested ones too), as views."""
    return type(obj)(**{f.name: rows_of(v, a, b) if dataclasses.is_dataclass(v) else None if v is None else v[a:b]
                        for f in dataclasses.fields(obj) for v in (getattr(obj, f.name),)})


def _rows(obj) -> int:
    """The number of rows of a dataclass of per-row arrays (its first present field's length)."""
    for f in dataclasses.fields(obj):
        v = getattr(obj, f.name)
        if v is not None and not dataclasses.is_dataclass(v):
            return len(v)
    raise ValueError(f"{type(obj).__name__} has no rows")


def _empty_like_joined(parts: list, jobs: list):
    """Uninitialised joined dataclass; appends (destination, start, source) copy jobs."""
    out = {}
    for f in dataclasses.fields(parts[0]):
        vals = [getattr(p, f.name) for p in parts]
        if dataclasses.is_dataclass(vals[0]):
            out[f.name] = _empty_like_joined(vals, jobs)
            continue
        present = [v for v in vals if v is not None]
        if not present:            # an absent field (e.g. the lobes of a scene without glossy materials)
            out[f.name] = None
            continue
        lengths = [len(v) if v is not None else _rows(p) for v, p in zip(vals, parts)]
        # A field only some parts have (the bump-mapped normals of Lobes) is zero in the others.
        alloc = np.empty if len(present) == len(vals) else np.zeros
        dst = alloc((sum(lengths),) + present[0].shape[1:], present[0].dtype)
        start = 0
        for i, (v, n) in enumerate(zip(vals, lengths)):
            if v is not None:
                jobs.append((i, dst, start, v))
            start += n
        out[f.name] = dst
    return type(parts[0])(**out)


def concat(parts: list, runner: "ChunkRunner | None" = None):
    """Join dataclasses of per-pixel arrays from consecutive ranges (inverse of rows_of).  With a
    runner, each part is copied into place on its own thread (the joins were a tenth of a frame's
    serial time)."""
    first = parts[0]
    if len(parts) == 1:
        return first
    jobs: list = []
    out = _empty_like_joined(parts, jobs)

    def copy_part(i):
        for j, dst, start, src in jobs:
            if j == i:
                dst[start:start + len(src)] = src
    if runner is None or runner._pool is None or in_worker():
        for i in range(len(parts)):
            copy_part(i)
    else:
        list(runner._pool.map(copy_part, range(len(parts))))
    return out
