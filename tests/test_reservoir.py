"""Reservoir storage (restir_gi_core/reservoir.py)."""
import numpy as np

from restir_gi_core.reservoir import Reservoirs
from stats_helpers import reservoirs_finite


def test_reservoir_storage_roundtrip():
    r = Reservoirs.empty(4, path_vertices=2)
    r.W[:] = [1, 0, 2, 0]
    r.s_inst[:] = [0, 0, -1, 1]
    r.path_tri[:, 0] = [5, 6, 7, 8]
    assert r.has_sample.tolist() == [True, False, False, False]
    t = r.take(np.array([3, 0]))
    assert t.W.tolist() == [0, 1] and t.path_tri[:, 0].tolist() == [8, 5] and reservoirs_finite(r)
    lean = r.take(np.array([3, 0]), paths=False)
    assert lean.path_tri.shape == (2, 0) and lean.W.tolist() == [0, 1]
    r.W[1] = np.nan
    assert not reservoirs_finite(r)
