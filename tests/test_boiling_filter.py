"""RTXDI's boiling filter (restir_gi_core/boiling_filter.py): which reservoirs it drops, and what it
does to a frame: it removes the bright outliers reuse would spread and little else."""
import numpy as np
import pytest

from restir_gi_core import RenderSettings
from restir_gi_core.boiling_filter import boiling, multiplier
from scenes import animate, cornell_box, glass_box, moving_block_box


def test_threshold_is_rtxdis():
    assert multiplier(1.0) == pytest.approx(1.0)
    assert multiplier(0.2) == pytest.approx(41.0)
    assert multiplier(0.0) > 1e6          # strength -> 0: nothing is dropped


def test_drops_what_is_far_above_its_group_only():
    w, h = 32, 32                          # four 16 x 16 groups
    weight = np.ones((h, w))
    weight[3, 4] = 60.0                    # group 0: 60 / mean 1.23 > 41
    weight[5, 20] = 30.0                   # group 1: 30 < 41 x its mean
    out = boiling(weight.ravel(), w, h, 0.2).reshape(h, w)
    assert out[3, 4] and not out[5, 20]
    assert out.sum() == 1
    # At strength 1 everything above its group's mean goes, the outliers and nothing of value 1.
    out1 = boiling(weight.ravel(), w, h, 1.0).reshape(h, w)
    assert out1[3, 4] and out1[5, 20] and out1.sum() == 2


def test_zero_weights_do_not_lower_the_average():
    """RTXDI averages the nonzero weights: a group of empty reservoirs with two samples, 1 and 2,
    has the average 1.5, so at strength 1 only the 2 goes (counting the zeros, both would)."""
    w, h = 16, 16
    weight = np.zeros(w * h)
    weight[10], weight[200] = 1.0, 2.0
    out = boiling(weight, w, h, 1.0)
    assert out[200] and not out[10] and out.sum() == 1


def test_odd_sizes_and_non_finite_weights():
    """A partial group averages its own pixels.  (An outlier counts in its group's mean, so at 0.2
    it can only be dropped in a group of more than 41 nonzero weights: strength 1 here.)"""
    w, h = 21, 7                           # partial groups at the right and the bottom
    weight = np.ones(w * h)
    weight[w * 6 + 20] = 1e3               # with 34 others in its 5 x 7 group: its mean is 29.5
    weight[w * 6 + 15] = 20.0              # group 0 (16 x 7): mean 1.17, so 20 goes too
    weight[5] = np.nan
    out = boiling(weight, w, h, 1.0)
    assert out[w * 6 + 20] and out[w * 6 + 15] and out[5] and out.sum() == 3
    weight[w * 6 + 15] = 1.0
    out = boiling(weight, w, h, 0.2)
    assert not out[w * 6 + 20] and out[5] and out.sum() == 1


def _frames(builder, strength, seed, frames=5, w=48, h=36, **kw):
    return animate(builder, RenderSettings(w, h, samples=1, max_bounces=3, integrator="restir", seed=seed,
                                           restir_boiling_filter=strength, **kw), frames)


def _direct_settings(strength, seed):
    """ReSTIR DI alone (no bounces) with the boiling filter at `strength`."""
    return RenderSettings(32, 32, samples=1, max_bounces=0, integrator="restir", seed=seed, restir_di=True,
                          restir_direct_samples=1, restir_boiling_filter=strength)


def test_the_filter_removes_a_caustics_outliers_and_little_energy():
    """The moving glass ball's caustics in ReSTIR GI's reservoirs: at RTXDI's strength 0.2 the
    brightest pixel of the last frame falls (10.3 -> 3.7 over three seeds, measured) while the image
    mean moves by a few percent (2.4 %); on the diffuse box nothing boils and the image stays as it
    is.  One direct-light path per chain: with the default four, light through the ball is path
    traced by all of them and never enters a reservoir (restir_gi.splits_specular_bounces), and
    the brightest pixel is 6.3 with or without the filter (measured)."""
    peak, mean, dropped = {}, {}, {}
    for s in (0.0, 0.2):
        runs = [_frames(glass_box, s, seed, restir_direct_samples=1) for seed in range(3)]
        last = [r[-1].passes["Combined"][..., :3].astype(np.float64) for r in runs]
        peak[s] = np.mean([im.max() for im in last])
        mean[s] = np.mean([im.mean() for im in last])
        dropped[s] = sum(fr.stats["boiling_dropped"] for r in runs for fr in r)
    assert dropped[0.0] == 0 and dropped[0.2] > 0
    assert peak[0.2] < 0.6 * peak[0.0], peak
    assert abs(mean[0.2] / mean[0.0] - 1) < 0.06, mean
    for seed in range(2):
        plain = _frames(moving_block_box, 0.0, seed)[-1].passes["Combined"]
        filtered = _frames(moving_block_box, 0.2, seed)
        assert abs(filtered[-1].passes["Combined"][..., :3].mean() / plain[..., :3].mean() - 1) < 0.01


def test_strength_outside_zero_one_is_refused():
    with pytest.raises(ValueError, match="boiling filter"):
        RenderSettings(8, 8, restir_boiling_filter=1.5).validate()


def test_the_filter_applies_to_direct_light_reservoirs_too():
    """ReSTIR DI's reservoirs (GI off: no bounces) go through the same filter: at strength 1 every
    reservoir above its group's average goes, which the image shows as lost direct light; at 0
    nothing is dropped and the image is the unfiltered one."""
    off, full = (animate(lambda f: cornell_box(), _direct_settings(s, 3), 2) for s in (0.0, 1.0))
    assert "direct_reuse" in full[-1].stats["effects"]
    assert sum(r.stats["boiling_dropped"] for r in off) == 0
    assert sum(r.stats["boiling_dropped"] for r in full) > 100
    lit = lambda rs: rs[-1].passes["Combined"][..., :3].astype(np.float64).mean()  # noqa: E731
    assert lit(full) < 0.9 * lit(off), (lit(full), lit(off))


def test_a_dropped_pixel_recovers_on_the_next_frame():
    """An emptied reservoir has M = 0 (RTXDI's empty reservoir): with the filter at strength 1 on one
    frame only, the next frame's direct light is back near the unfiltered level (with M kept, the
    history's M / (M + 1) share kept it at 0.44 of it, measured)."""
    def run(strengths, seed):
        rs = animate(lambda f: cornell_box(), lambda f: _direct_settings(strengths[f - 1], seed), len(strengths))
        return [r.passes["Combined"][..., :3].astype(np.float64).mean() for r in rs]
    ratio = []
    for seed in range(3):
        plain = run([0.0] * 8, seed)
        once = run([0.0] * 6 + [1.0, 0.0], seed)
        ratio.append(once[-1] / plain[-1])
        assert once[-2] < 0.9 * plain[-2]       # the filtered frame itself is darker
    assert np.mean(ratio) > 0.9, ratio
