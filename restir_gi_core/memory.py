"""Ordinary (4 KiB) pages for the renderer's large arrays.

numpy asks Linux for transparent huge pages (``madvise(MADV_HUGEPAGE)``) on every array of 4 MiB and
more.  Where the kernel's THP ``defrag`` setting is ``madvise`` (a common default), the first touch
of such an array compacts memory synchronously until it finds free 2 MiB pages.  On a machine whose
memory is fragmented that stalls: touching 144 MB of fresh float32 arrays took 1.2-1.45 s with
numpy's default and 0.06-0.07 s without it, in the same minute on this project's machine (the
frame-2 spike of ``build.py benchmark --large-scene``, whose ``--compare-huge-pages`` measures it in
the renderer).  A frame allocates its geometry, G-buffer and reservoirs afresh, so the renderer
turns the advice off while it runs and restores numpy's setting afterwards.
"""
from __future__ import annotations

import threading
from contextlib import contextmanager

try:    # numpy 1.x; numpy 2 moved it to numpy._core
    from numpy.core.multiarray import _set_madvise_hugepage
except ImportError:   # pragma: no cover - depends on the numpy Blender bundles
    try:
        from numpy._core.multiarray import _set_madvise_hugepage
    except ImportError:
        _set_madvise_hugepage = None

_lock = threading.Lock()
_depth = 0
_saved = None
# Tests and the benchmark's A/B switch it; False keeps numpy's own advice inside regular_pages.
ENABLED = True


@contextmanager
def regular_pages():
    """Within the block numpy allocates without huge-page advice (nested and concurrent blocks share
    one switch: the outermost restores numpy's setting)."""
    global _depth, _saved
    if _set_madvise_hugepage is None or not ENABLED:
        yield
        return
    with _lock:
        if _depth == 0:
            _saved = _set_madvise_hugepage(False)
        _depth += 1
    try:
        yield
    finally:
        with _lock:
            _depth -= 1
            if _depth == 0:
                _set_madvise_hugepage(bool(_saved))


def huge_page_advice() -> bool | None:
    """numpy's current setting (None where numpy has no such switch)."""
    if _set_madvise_hugepage is None:
        return None
    with _lock:
        cur = _set_madvise_hugepage(False)
        _set_madvise_hugepage(cur)
    return bool(cur)


__all__ = ["regular_pages", "huge_page_advice", "ENABLED"]
