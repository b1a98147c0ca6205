"""The microfacet albedo lookup tables as Cycles reads them: the stored tables and `lookup`.

The tables themselves (what each entry means, how they are computed) are in microfacet_tables.py;
this module only knows their names, shapes and file, so that microfacet.py can read them without
importing the generator (which needs microfacet.sample).  Layout is Cycles' (cycles_precompute.cpp,
scene/shader.tables): a table of nx x ny x nz entries is stored as an array of shape (nz, ny, nx)
(1D: (nx,), 2D: (ny, nx)); x is the first argument of lookup_table_read_*D (always roughness),
y the second, z the third.  The arrays are float32, keyed by name, in data/microfacet_tables.npz.
"""
from __future__ import annotations

import os

import numpy as np

TABLES_PATH = os.path.join(os.path.dirname(os.path.abspath(__file__)), "data", "microfacet_tables.npz")
BUILD_COMMAND = "python3 build.py tables"

# name -> stored shape (nz, ny, nx) with the unit axes dropped, as Cycles' PrecomputeTerm nx, ny, nz.
TABLE_SHAPES = {
    "ggx_E": (32, 32),
    "ggx_Eavg": (32,),
    "ggx_glass_E": (16, 16, 16),
    "ggx_glass_Eavg": (16, 16),
    "ggx_glass_inv_E": (16, 16, 16),
    "ggx_glass_inv_Eavg": (16, 16),
    "ggx_gen_schlick_ior_s": (16, 16, 16),
    "ggx_gen_schlick_s": (16, 16, 16),
}

_cache: dict = {}


class MissingTablesError(FileNotFoundError):
    """The table file has not been generated."""


def load_tables(path: str | None = None) -> dict:
    """name -> float32 array, read once from the .npz (TABLES_PATH unless `path`) and cached."""
    path = os.path.abspath(path or TABLES_PATH)
    if path not in _cache:
        if not os.path.exists(path):
            raise MissingTablesError(
                f"microfacet lookup tables not found at {path}; create them with `{BUILD_COMMAND}`")
        with np.load(path) as f:
            tables = {name: np.asarray(f[name], np.float32) for name in f.files}
        missing = [n for n in TABLE_SHAPES if n not in tables or tables[n].shape != TABLE_SHAPES[n]]
        if missing:
            raise MissingTablesError(
                f"{path} lacks tables {missing} (or has the wrong shapes); recreate it with `{BUILD_COMMAND}`")
        _cache[path] = tables
    return _cache[path]


def clear_cache() -> None:
    """Forget the loaded tables (after the file was rewritten)."""
    _cache.clear()


def _axis(x, size: int):
    """Cycles lookup_table_read's index arithmetic along one axis: saturate, scale to the grid,
    clamp the index, interpolation weight t."""
    x = np.clip(np.nan_to_num(np.asarray(x, np.float64), nan=0.0), 0.0, 1.0) * (size - 1)
    index = np.minimum(x.astype(np.int64), size - 1)
    nindex = np.minimum(index + 1, size - 1)
    return index, nindex, x - index


def lookup_array(table: np.ndarray, x, y=None, z=None) -> np.ndarray:
    """Cycles lookup_table_read / _2D / _3D on an explicit array (shape (nx,), (ny, nx) or
    (nz, ny, nx)), vectorised: the coordinates broadcast against each other; float64 result."""
    table = np.asarray(table, np.float64)
    if table.ndim == 1:
        i0, i1, t = _axis(x, table.shape[0])
        return (1.0 - t) * table[i0] + t * table[i1]
    if table.ndim == 2:
        x, y = np.broadcast_arrays(np.asarray(x, np.float64), np.asarray(y, np.float64))
        j0, j1, ty = _axis(y, table.shape[0])
        return _read_2d(table, x, j0, j1, ty)
    x, y, z = np.broadcast_arrays(np.asarray(x, np.float64), np.asarray(y, np.float64),
                                  np.asarray(z, np.float64))
    k0, k1, tz = _axis(z, table.shape[0])
    j0, j1, ty = _axis(y, table.shape[1])
    a = _read_2d_slices(table, k0, x, j0, j1, ty)
    b = _read_2d_slices(table, k1, x, j0, j1, ty)
    return (1.0 - tz) * a + tz * b


def _read_2d(table, x, j0, j1, ty):
    """lookup_table_read_2D: interpolate along y between two lookup_table_read rows."""
    i0, i1, tx = _axis(x, table.shape[1])
    r0 = (1.0 - tx) * table[j0, i0] + tx * table[j0, i1]
    r1 = (1.0 - tx) * table[j1, i0] + tx * table[j1, i1]
    return (1.0 - ty) * r0 + ty * r1


def _read_2d_slices(table, k, x, j0, j1, ty):
    """lookup_table_read_2D in the z-slice k (per element) of a 3D table."""
    i0, i1, tx = _axis(x, table.shape[2])
    r0 = (1.0 - tx) * table[k, j0, i0] + tx * table[k, j0, i1]
    r1 = (1.0 - tx) * table[k, j1, i0] + tx * table[k, j1, i1]
    return (1.0 - ty) * r0 + ty * r1


def lookup(name: str, x, y=None, z=None) -> np.ndarray:
    """Cycles lookup_table_read(x) / _2D(x, y) / _3D(x, y, z) of the stored table `name`
    (x = roughness, y = cos or z-parameter, z = IOR / exponent parameter, all in 0..1)."""
    table = load_tables()[name]
    need = table.ndim
    given = 1 + (y is not None) + (z is not None)
    if given != need:
        raise ValueError(f"table {name} is {need}D; lookup got {given} coordinates")
    return lookup_array(table, x, y, z)
