"""Pixel-chunk parallelism (restir_gi_core/parallel.py) must not change a single pixel: every random
number is keyed by pixel, and spatial reuse reads neighbours across chunk borders."""
import numpy as np
import pytest

from restir_gi_core import RenderSettings, parallel, render_frame
from restir_gi_core.parallel import chunk_bounds
from scenes import glossy_box, moving_block_box


def test_chunk_bounds_cover_the_range_once():
    for n, chunk in ((1, 8), (10, 3), (100, 100), (1000, 7)):
        b = chunk_bounds(n, chunk)
        assert b[0][0] == 0 and b[-1][1] == n
        assert all(x[1] == y[0] for x, y in zip(b[:-1], b[1:]))
        assert max(y - x for x, y in b) <= chunk


def _render(chunk, settings, builder, frames):
    r = parallel.runner(2)
    old = r.chunk
    r.chunk = chunk
    try:
        hist, out = None, None
        for f in range(1, frames + 1):
            sc = builder(f)
            sc.frame = f
            out = render_frame(sc, settings, history=hist)
            hist = out.history
        return out
    finally:
        r.chunk = old


@pytest.mark.parametrize("integrator", ["pt", "restir"])
def test_chunked_frames_equal_one_chunk(integrator):
    # 24x20 = 480 pixels in chunks of 37: ranges that end mid-row, and neighbours in other chunks.
    s = RenderSettings(24, 20, samples=2, max_bounces=3, integrator=integrator, seed=3, threads=2)
    frames = 3 if integrator == "restir" else 1
    one = _render(10 ** 9, s, moving_block_box, frames)
    many = _render(37, s, moving_block_box, frames)
    for k in one.passes:
        np.testing.assert_array_equal(one.passes[k], many.passes[k], err_msg=k)
    if integrator == "restir":
        assert many.stats["reused_spatial"] == one.stats["reused_spatial"] > 0
        assert many.stats["reused_temporal"] == one.stats["reused_temporal"] > 0


def test_chunked_restir_di_equals_one_chunk():
    # ReSTIR DI's initial, temporal and final passes run chunk by chunk too.
    s = RenderSettings(24, 20, samples=1, max_bounces=2, integrator="restir", seed=5, threads=2,
                       restir_di=True, restir_direct_samples=1, restir_di_spatial_passes=1)
    one = _render(10 ** 9, s, moving_block_box, 3)
    many = _render(37, s, moving_block_box, 3)
    for k in one.passes:
        np.testing.assert_array_equal(one.passes[k], many.passes[k], err_msg=k)
    assert many.stats["reused_temporal_direct"] == one.stats["reused_temporal_direct"] > 0


def test_chunked_glossy_restir_equals_one_chunk():
    s = RenderSettings(20, 16, samples=1, max_bounces=2, integrator="restir", seed=1, threads=2)
    one = _render(10 ** 9, s, lambda f: glossy_box(), 2)
    many = _render(29, s, lambda f: glossy_box(), 2)
    np.testing.assert_array_equal(one.passes["Combined"], many.passes["Combined"])


def test_chunked_frames_with_the_static_bvh_split_equal_one_chunk(monkeypatch):
    from restir_gi_core import tracer
    monkeypatch.setattr(tracer, "STATIC_SPLIT_MIN_TRIANGLES", 1)
    s = RenderSettings(24, 20, samples=1, max_bounces=2, integrator="restir", seed=8, threads=2)

    def run(chunk):
        tracer.STATIC_CACHE.clear()
        return _render(chunk, s, moving_block_box, 3)
    one, many = run(10 ** 9), run(37)
    assert many.stats["bvh_static_reused"] and many.stats["bvh_static_triangles"] > 0
    for k in one.passes:
        np.testing.assert_array_equal(one.passes[k], many.passes[k], err_msg=k)


def test_threaded_chunk_counts_are_a_multiple_of_the_threads():
    from restir_gi_core.parallel import ChunkRunner
    r = ChunkRunner(2, chunk=1000)
    try:
        for n in (16384, 16385, 20001, 230400):
            b = r.bounds(n)
            assert len(b) % 2 == 0 and b[0][0] == 0 and b[-1][1] == n
            assert all(x[1] == y[0] for x, y in zip(b[:-1], b[1:]))
            assert max(y - x for x, y in b) <= 1000
    finally:
        r.close()


def test_mid_sized_frames_are_split_between_threads():
    from restir_gi_core.parallel import MIN_SPLIT_PIXELS, ChunkRunner
    r = ChunkRunner(2, chunk=10 ** 6)
    try:
        seen = r.map(lambda a, b: (a, b), MIN_SPLIT_PIXELS)
        assert len(seen) == 2 and seen[0][0] == 0 and seen[-1][1] == MIN_SPLIT_PIXELS
        assert len(r.map(lambda a, b: (a, b), MIN_SPLIT_PIXELS - 1)) == 1
    finally:
        r.close()


def test_balanced_bounds_move_towards_equal_cost():
    from restir_gi_core.parallel import balanced_bounds
    bounds = [(0, 500), (500, 1000)]
    # The second half cost three times the first: the equal-cost edge is at 2/3 (full step), the
    # default half step goes half way there.
    new = balanced_bounds(bounds, [1.0, 3.0], max_chunk=10 ** 6, step=1.0)
    assert new == [(0, 666), (666, 1000)] or new == [(0, 667), (667, 1000)]
    half = balanced_bounds(bounds, [1.0, 3.0], max_chunk=10 ** 6)
    assert half[0][1] == round(500 + 0.5 * (2000 / 3 - 500))
    assert balanced_bounds(bounds, [2.0, 2.0], max_chunk=10 ** 6) == bounds
    # Four chunks cover the range in order; a move that would exceed the largest chunk is not made.
    b4 = [(0, 250), (250, 500), (500, 750), (750, 1000)]
    new4 = balanced_bounds(b4, [4.0, 1.0, 1.0, 1.0], max_chunk=10 ** 6)
    assert new4[0] == (0, new4[0][1]) and new4[-1][1] == 1000 and new4[0][1] < 250
    assert all(x[1] == y[0] and x[0] < x[1] for x, y in zip(new4[:-1], new4[1:]))
    assert balanced_bounds(bounds, [1.0, 3.0], max_chunk=520) == bounds


def test_moving_chunk_edges_leave_the_image_unchanged(monkeypatch):
    """Chunk edges that differ from stage to stage and from frame to frame -- what cost balancing
    (balanced_bounds) does with measured times -- leave every pass equal to the one-chunk render.
    The edges come from a seeded generator instead of timings, so the test does not depend on the
    machine's speed."""
    from restir_gi_core.parallel import MIN_SPLIT_PIXELS
    s = RenderSettings(128, 130, samples=1, max_bounces=2, integrator="restir", seed=4, threads=2)
    assert s.width * s.height >= MIN_SPLIT_PIXELS
    r = parallel.runner(2)
    rng = np.random.default_rng(5)
    seen = set()

    def random_bounds(n, site=None, min_split=MIN_SPLIT_PIXELS):
        if n < min_split:
            return [(0, n)]
        parts = int(rng.integers(2, 5))
        edges = [0, *sorted(rng.choice(np.arange(1, n), parts - 1, replace=False).tolist()), n]
        seen.add(tuple(edges))
        return list(zip(edges[:-1], edges[1:]))
    with monkeypatch.context() as m:
        m.setattr(r, "bounds", random_bounds)
        moved = _render(r.chunk, s, moving_block_box, 4)
    with monkeypatch.context() as m:
        m.setattr(r, "bounds", lambda n, site=None, min_split=None: [(0, n)])
        one = _render(r.chunk, s, moving_block_box, 4)
    assert len(seen) > 10
    for k in one.passes:
        np.testing.assert_array_equal(one.passes[k], moved.passes[k], err_msg=k)


@pytest.mark.parametrize("threads", [1, 2])
def test_samples_traced_together_equal_one_sample_per_pass(monkeypatch, threads):
    """A small frame's path-traced samples go through trace_paths several at a time
    (path_tracer.samples_per_call): every pass bit for bit as one sample per pass, depth of field
    and the Denoising Data passes included, and on_sample sees the film after each sample."""
    import dataclasses
    from restir_gi_core import path_tracer
    sc = moving_block_box(1)
    sc.camera = dataclasses.replace(sc.camera, aperture_size=0.05, focus_distance=3.0)
    s = RenderSettings(20, 12, samples=7, max_bounces=3, seed=9, threads=threads, denoising_passes=True)
    assert path_tracer.samples_per_call(20 * 12, 7, parallel.runner(threads)) == 7
    # Passes fill the runner's chunks: 160x90 takes 4 samples a pass on one thread (65 536 rows),
    # 18 on two (2 x 131 072); a frame larger than that, one.
    one_thread, two = parallel.ChunkRunner(1), parallel.ChunkRunner(2)
    try:
        assert path_tracer.samples_per_call(160 * 90, 64, one_thread) == 4
        assert path_tracer.samples_per_call(160 * 90, 64, two) == 18
        assert path_tracer.samples_per_call(640 * 360, 16, two) == 1
    finally:
        two.close()

    def render(per_call):
        monkeypatch.setattr(path_tracer, "samples_per_call", lambda n, samples, runner: per_call)
        seen = []
        r = render_frame(sc, s, on_sample=lambda k, film: seen.append((k, film.samples, film.radiance.copy())))
        return r, seen
    one, seen_one = render(1)
    for per_call in (3, 7):     # passes of 3, 3 and 1 samples; one pass of all 7
        r, seen = render(per_call)
        for k in one.passes:
            np.testing.assert_array_equal(one.passes[k], r.passes[k], err_msg=f"{per_call} {k}")
        assert [(k, m) for k, m, _ in seen] == [(k, k) for k in range(1, 8)]
        for (_, _, a), (_, _, b) in zip(seen_one, seen):
            np.testing.assert_array_equal(a, b)
    assert "Denoising Albedo" in one.passes


@pytest.mark.parametrize("threads", [1, 2])
def test_small_frames_split_their_spatial_passes_between_threads(monkeypatch, threads):
    """A frame of at least spatial_reuse.SPLIT_MIN_PIXELS (but below MIN_SPLIT_PIXELS) runs its
    spatial passes in one chunk per thread; the image is the one thread's.  Two frames of two
    passes each: every pass index is seen once per frame."""
    from restir_gi_core import parallel as par, spatial_reuse
    assert spatial_reuse.SPLIT_MIN_PIXELS < par.MIN_SPLIT_PIXELS
    w, h = 80, 60
    assert spatial_reuse.SPLIT_MIN_PIXELS <= w * h < par.MIN_SPLIT_PIXELS
    calls = []
    original = spatial_reuse.spatial_pass

    def recorded(ctx, gbuf, res, p_own, term_own, radius, keys, pass_index, a, b, *rest):
        calls.append((pass_index, a, b))
        return original(ctx, gbuf, res, p_own, term_own, radius, keys, pass_index, a, b, *rest)
    monkeypatch.setattr(spatial_reuse, "spatial_pass", recorded)

    def render(t):
        s = RenderSettings(w, h, samples=1, max_bounces=2, integrator="restir", seed=6, threads=t)
        return _render(10 ** 9, s, moving_block_box, 2)
    one = render(1)
    calls.clear()
    out = render(threads)
    per_pass = {}
    for k, a, b in calls:
        per_pass.setdefault(k, []).append((a, b))
    assert sorted(per_pass) == [0, 1] and all(len(v) == 2 * threads for v in per_pass.values())
    for v in per_pass.values():
        for frame in (v[:threads], v[threads:]):
            assert frame[0][0] == 0 and frame[-1][1] == w * h
            assert all(x[1] == y[0] for x, y in zip(frame[:-1], frame[1:]))
    for k in one.passes:
        np.testing.assert_array_equal(one.passes[k], out.passes[k], err_msg=k)
