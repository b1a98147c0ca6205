"""The one owner of ReSTIR GI history between frames (restir_gi_core/history_cache.py)."""
import numpy as np
import pytest

from restir_gi_core import HistoryCache, RenderSettings
from scenes import cornell_box, moving_block_box


def settings(**kw):
    return RenderSettings(16, 16, **{**dict(samples=1, max_bounces=2, integrator="restir", seed=9), **kw})


def frame(f, builder=moving_block_box):
    sc = builder(f)
    sc.frame = f
    return sc


def test_a_frame_that_raises_can_be_rendered_again(monkeypatch):
    """A render that fails mid-frame leaves the previous frame's history usable: rendering the same
    frame again reuses it (the renderer no longer closes a history it does not own)."""
    import restir_gi_core.restir_gi as rg
    cache, s = HistoryCache(), settings()
    cache.render_frame("shot", frame(1), s)

    def fail(*args, **kwargs):
        raise RuntimeError("simulated failure in spatial reuse")
    with monkeypatch.context() as m:
        m.setattr(rg, "spatial_reuse", fail)
        with pytest.raises(RuntimeError, match="simulated"):
            cache.render_frame("shot", frame(2), s)
    again = cache.render_frame("shot", frame(2), s)
    assert again.stats["reused_temporal"] > 0 and np.isfinite(again.passes["Combined"]).all()


def test_put_closes_the_history_it_replaces_and_keys_are_separate():
    cache, s = HistoryCache(), settings()
    first = cache.render_frame("a", frame(1), s).history
    cache.render_frame("b", frame(1), s)
    second = cache.render_frame("a", frame(2), s).history
    assert first.closed and not second.closed and len(cache) == 2
    assert cache.get("a", frame(3), s) is second and cache.get("b", frame(2), s) is not None
    assert cache.get("a", frame(5), s) is None            # not the next frame: no reuse
    cache.clear()
    assert second.closed and len(cache) == 0


def test_cancelled_and_path_traced_frames_leave_no_history():
    cache, s = HistoryCache(), settings()
    h1 = cache.render_frame("k", frame(1), s).history
    r = cache.render_frame("k", frame(2), s, should_cancel=lambda: True)
    assert r.cancelled and r.film.samples == 0 and h1.closed and len(cache) == 0
    cache.render_frame("k", frame(2), s)
    cache.render_frame("k", frame(3), settings(integrator="pt"))
    assert len(cache) == 0


def test_history_folder_resumes_an_interrupted_render(tmp_path):
    s = settings()
    cache = HistoryCache()
    cache.render_frame("k", frame(1), s, folder=str(tmp_path))
    restarted = HistoryCache()                              # a new process: nothing in memory
    r = restarted.render_frame("k", frame(2), s, folder=str(tmp_path))
    assert r.stats["reused_temporal"] > 0
    fresh = HistoryCache().render_frame("k", frame(4), s, folder=str(tmp_path))   # the file is of frame 2
    assert fresh.stats["reused_temporal"] == 0


def test_an_unreadable_history_file_is_a_warning(tmp_path):
    from restir_gi_core import history_io
    s = settings()
    with open(history_io.path_for(str(tmp_path), "k"), "wb") as f:
        f.write(b"not an npz file")
    said = []
    r = HistoryCache().render_frame("k", frame(2), s, folder=str(tmp_path), warn=said.append)
    assert r.stats["reused_temporal"] == 0 and len(said) == 1 and "unreadable" in said[0]


def test_warm_up_frames_give_a_single_frame_history():
    s = settings()
    asked = []

    def scene_at(f):
        asked.append(f)
        return moving_block_box(f)
    r = HistoryCache().render_frame("k", frame(5), s, warmup_frames=2, scene_at=scene_at)
    assert asked == [3, 4] and r.stats["reused_temporal"] > 0
    cold = HistoryCache().render_frame("k", frame(5), s)
    assert cold.stats["reused_temporal"] == 0


def test_warm_up_is_skipped_when_history_exists_and_stops_on_cancel():
    s = settings()
    cache = HistoryCache()
    cache.render_frame("k", frame(1, lambda f: cornell_box()), s)
    asked = []
    cache.render_frame("k", frame(2, lambda f: cornell_box()), s, warmup_frames=3, scene_at=asked.append)
    assert asked == []
    calls = []
    r = HistoryCache().render_frame("k", frame(9), s, warmup_frames=3, scene_at=lambda f: calls.append(f) or moving_block_box(f),
                                    should_cancel=lambda: True)
    assert calls == [] and r.cancelled
