"""Spatial reuse (restir_gi_core/spatial_reuse.py): the last pass's shading over all its candidates is
exactly the expectation of the selection-based shading over the pass's selection."""
import numpy as np
import pytest

from restir_gi_core import RenderSettings, render_frame
from restir_gi_core import restir_gi
from restir_gi_core import rng as rng_mod
from restir_gi_core import spatial_reuse as sr
from scenes import cornell_box, glossy_box, screened_box


def _last_pass_inputs(monkeypatch, scene, settings):
    """The arguments of the frame's last spatial pass (a copy of everything it changes in place)."""
    seen = []
    original = restir_gi.spatial_reuse

    def capturing(ctx, gbuf, res, radius, keys, k, stats, shade_all=False):
        if shade_all:
            seen.append((ctx, gbuf, res, radius.copy(), keys, k, stats))
        return original(ctx, gbuf, res, radius, keys, k, stats, shade_all=shade_all)
    monkeypatch.setattr(restir_gi, "spatial_reuse", capturing)
    render_frame(scene, settings)
    monkeypatch.undo()
    assert len(seen) == 1
    return seen[0]


@pytest.mark.parametrize("scene,unbiased", [(lambda: cornell_box("area"), True), (lambda: cornell_box("area"), False),
                                            (glossy_box, True), (lambda: screened_box(1), True)],
                         ids=["cornell", "cornell-biased", "glossy", "transparent"])
def test_shading_all_candidates_is_the_expectation_of_the_selection(monkeypatch, scene, unbiased):
    """For every pixel: the pass's light over all candidates equals sum_j P(j) shade(j), where
    shade(j) is the ordinary shading (restir_gi.shade) of the reservoir the pass makes when its
    selection draws candidate j (a uniform in the middle of j's share), P(j) = w_j / sum(w)."""
    s = RenderSettings(24, 24, samples=1, max_bounces=2, integrator="restir", seed=3, threads=1,
                       restir_temporal=False, restir_spatial_passes=2, restir_unbiased=unbiased)
    ctx, gbuf, res, radius, keys, k, stats = _last_pass_inputs(monkeypatch, scene(), s)
    weights = []
    combine = sr.combine

    def recording(*a):
        out = combine(*a)
        weights.append(np.stack(out[4], axis=1))
        return out
    monkeypatch.setattr(sr, "combine", recording)
    _res, light = sr.spatial_reuse(ctx, gbuf, res, radius.copy(), keys, k, stats, shade_all=True)
    w = weights.pop()                                    # (valid pixels, k + 1), the canonical first
    rows = np.flatnonzero(gbuf.valid)
    assert w.shape[0] == len(rows)
    total = w.sum(axis=1)
    expected = np.zeros((len(rows), 3))
    uniform = rng_mod.uniform
    drawn = [0]
    for j in range(w.shape[1]):
        has = w[:, j] > 0
        if not has.any():
            continue
        mid = np.where(has, (w[:, :j].sum(axis=1) + 0.5 * w[:, j]) / np.where(total > 0, total, 1), 0.0)

        def select_j(keys_, tag, index, dims, mid=mid):
            if tag == "restir_select":
                drawn[0] += 1
                return mid[:, None]
            return uniform(keys_, tag, index, dims)
        monkeypatch.setattr(sr.rng_mod, "uniform", select_j)
        out = sr.spatial_reuse(ctx, gbuf, res, radius.copy(), keys, k, stats)
        monkeypatch.setattr(sr.rng_mod, "uniform", uniform)
        shaded = restir_gi.shade(ctx, gbuf, out)[rows]
        expected += np.where(has, w[:, j] / np.where(total > 0, total, 1), 0.0)[:, None] * shaded
    assert drawn[0] >= 2
    lit = total > 0
    assert lit.mean() > 0.5 and (w[lit][:, 1:] > 0).any(axis=1).mean() > 0.3    # neighbours do take part
    np.testing.assert_allclose(light[rows], expected, rtol=1e-5, atol=1e-9 * np.abs(expected).max())
