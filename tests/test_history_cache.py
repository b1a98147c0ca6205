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
    with open(history_io.path_for(str(tmp_path), "k", 1), "wb") as f:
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


def _damage(kind):
    """A function turning a good history file's bytes into a damaged one."""
    import io

    def rewrite(data, change):
        with np.load(io.BytesIO(data)) as z:
            arrays = {k: z[k] for k in z.files}
        change(arrays)
        buf = io.BytesIO()
        np.savez(buf, **arrays)
        return buf.getvalue()

    def field(arrays, suffix):
        return next(k for k in arrays if k.endswith(suffix))
    return {
        "truncated": lambda d: d[: len(d) // 2],
        "bit flip": lambda d: d[:1000] + bytes([d[1000] ^ 0xFF]) + d[1001:],
        "short array": lambda d: rewrite(d, lambda a: a.__setitem__(field(a, "res.W"), a[field(a, "res.W")][:-3])),
        "index out of range": lambda d: rewrite(d, lambda a: a.__setitem__(field(a, "gbuf.tri"),
                                                                             a[field(a, "gbuf.tri")] + 10 ** 6)),
        "NaN weights": lambda d: rewrite(d, lambda a: a.__setitem__(field(a, "res.W"),
                                                                    np.full_like(a[field(a, "res.W")], np.nan))),
        "missing array": lambda d: rewrite(d, lambda a: a.pop(field(a, "res.M"))),
        "not JSON": lambda d: rewrite(d, lambda a: a.__setitem__("meta", np.frombuffer(b"{oops", np.uint8))),
    }[kind]


@pytest.mark.parametrize("kind", ["truncated", "bit flip", "short array", "index out of range", "NaN weights",
                                  "missing array", "not JSON"])
def test_a_damaged_history_file_is_a_warning_and_a_fresh_start(tmp_path, kind):
    """Every kind of damage gives one clear warning naming the file, and the frame renders as if
    there were no history -- the same image as a cold start."""
    from restir_gi_core import history_io, render_frame
    s = settings()
    HistoryCache().render_frame("k", frame(1), s, folder=str(tmp_path))
    path = history_io.path_for(str(tmp_path), "k", 1)
    with open(path, "rb") as f:
        good = f.read()
    with open(path, "wb") as f:
        f.write(_damage(kind)(good))
    said = []
    r = HistoryCache().render_frame("k", frame(2), s, folder=str(tmp_path), warn=said.append)
    assert len(said) == 1 and "restir_history_k_" in said[0] and "_f1.npz" in said[0] and "damaged" in said[0], said
    assert r.stats["reused_temporal"] == 0
    assert np.array_equal(r.passes["Combined"], render_frame(frame(2), s).passes["Combined"])


def read_while_running(processes, folder, key, frames, s) -> int:
    """Load every history file of `frames` over and over while the processes run (history_io.load
    raises ValueError on a damaged file); checks they all succeeded; returns how many loads found one."""
    from restir_gi_core import history_io
    reads = 0
    while any(p.poll() is None for p in processes):
        for f in frames:
            h = history_io.load(folder, key, f, s)
            if h is not None:
                reads += 1
                h.close()
    outs = [p.communicate() for p in processes]
    assert all(p.returncode == 0 for p in processes), outs
    return reads


_WRITER = """
import sys
from restir_gi_core import history_io, RenderSettings
src, dst, count = sys.argv[1], sys.argv[2], int(sys.argv[3])
s = RenderSettings(16, 16, samples=1, max_bounces=2, integrator="restir", seed=9)
h = history_io.load(src, "k", 1, s)
for _ in range(count):
    history_io.save(dst, "k", h)
print("wrote", count)
"""


def test_concurrent_writers_never_leave_a_damaged_file(tmp_path):
    """Two processes (farm workers) save the same key into one folder over and over while this one
    reads it: every read finds a whole, consistent file (writes are atomic renames of per-writer
    temporary files), and no temporary file is left behind.  Measured with writers that rewrite the
    file in place instead: 1917 of 1918 reads found it damaged."""
    import os
    import subprocess
    import sys
    from restir_gi_core import history_io
    s = settings()
    src, shared = tmp_path / "src", tmp_path / "shared"
    HistoryCache().render_frame("k", frame(1), s, folder=str(src))
    os.makedirs(shared)
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    env = dict(os.environ, PYTHONPATH=root)
    writers = [subprocess.Popen([sys.executable, "-c", _WRITER, str(src), str(shared), "40"], env=env,
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for _ in range(2)]
    assert read_while_running(writers, str(shared), "k", [1], s) > 0
    assert os.listdir(shared) == [os.path.basename(history_io.path_for(str(shared), "k", 1))]


# -- render farms: chunks of one animation in separate processes (restir_gi_core/chunk_plan.py) --------
def render_chunks(chunks, s, folder=None, fail_at=None):
    """Each chunk in its own HistoryCache (a farm task is a new process): frame -> Combined of the
    frames it writes.  fail_at: a frame whose render raises (a worker crash), after which that
    chunk stops."""
    out = {}
    for c in chunks:
        cache = HistoryCache()
        for f in c.frames:
            if f == fail_at:
                break
            r = cache.render_frame("shot", frame(f), s, folder=folder, warmup_frames=c.warmup, scene_at=moving_block_box)
            out[f] = r.passes["Combined"]
    return out


def test_chunks_warm_up_and_the_first_chunk_is_the_continuous_render():
    """Without a shared folder, each chunk renders its warm-up frames first.  The first chunk is the
    continuous render (which warms up the same way before its first frame), bit for bit; a later
    chunk's first frame is finite but not identical (its history is shorter)."""
    from restir_gi_core.chunk_plan import plan
    s = settings()
    continuous = render_chunks(plan("1-6", 6, 2), s)
    chunked = render_chunks(plan("1-6", 3, 2), s)
    assert sorted(chunked) == list(range(1, 7))
    for f in (1, 2, 3):
        assert np.array_equal(chunked[f], continuous[f]), f
    assert all(np.isfinite(chunked[f]).all() for f in chunked)
    assert not np.array_equal(chunked[4], continuous[4])


def test_chunks_with_a_shared_history_folder_give_the_continuous_render(tmp_path):
    """Chunks rendered one after another into one history folder: each starts from the file the chunk
    before it left, so every frame equals the continuous render's, and the folder keeps one file per
    chunk (each writer removes only its own older files)."""
    import os
    from restir_gi_core import history_io
    from restir_gi_core.chunk_plan import plan
    s = settings()
    continuous = render_chunks(plan("1-8", 8, 2), s)
    shared = render_chunks(plan("1-8", 3, 2), s, folder=str(tmp_path))
    for f in range(1, 9):
        assert np.array_equal(shared[f], continuous[f]), f
    assert sorted(os.listdir(tmp_path)) == sorted(os.path.basename(history_io.path_for(str(tmp_path), "shot", f))
                                                  for f in (3, 6, 8))


def test_a_failed_chunk_retried_by_the_farm_resumes_correctly(tmp_path):
    """Chunk 4-6 crashes at frame 5 (after frame 4 was saved); the farm runs the task again, in a new
    process.  The retry reads the history chunk 1-3 left, renders the same images as the continuous
    render, and leaves no file of the crashed attempt behind."""
    import os
    from restir_gi_core import history_io
    from restir_gi_core.chunk_plan import plan
    s = settings()
    continuous = render_chunks(plan("1-6", 6, 2), s)
    chunks = plan("1-6", 3, 2)
    render_chunks(chunks[:1], s, folder=str(tmp_path))
    crashed = render_chunks(chunks[1:], s, folder=str(tmp_path), fail_at=5)
    assert sorted(crashed) == [4]
    retried = render_chunks(chunks[1:], s, folder=str(tmp_path))
    for f in (4, 5, 6):
        assert np.array_equal(retried[f], continuous[f]), f
    assert sorted(os.listdir(tmp_path)) == sorted(os.path.basename(history_io.path_for(str(tmp_path), "shot", f))
                                                  for f in (3, 6))


_CHUNK = """
import sys
sys.path.insert(0, sys.argv[4])
from restir_gi_core import HistoryCache, RenderSettings
from scenes import moving_block_box
first, last, folder = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3]
s = RenderSettings(16, 16, samples=1, max_bounces=2, integrator="restir", seed=9)
cache = HistoryCache()
for f in range(first, last + 1):
    sc = moving_block_box(f)
    sc.frame = f
    cache.render_frame("shot", sc, s, folder=folder, warmup_frames=2, scene_at=moving_block_box)
print("chunk", first, last)
"""


def test_concurrent_chunks_share_a_history_folder(tmp_path):
    """Two chunks render at the same time into one folder while this process reads every history
    file it finds: no read sees a damaged file, and the folder ends with each chunk's last frame."""
    import os
    import subprocess
    import sys
    from restir_gi_core import history_io
    s = settings()
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    env = dict(os.environ, PYTHONPATH=root)
    workers = [subprocess.Popen([sys.executable, "-c", _CHUNK, str(a), str(b), str(tmp_path), os.path.join(root, "tests")],
                                env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
               for a, b in ((1, 4), (5, 8))]
    assert read_while_running(workers, str(tmp_path), "shot", range(1, 9), s) > 0
    assert sorted(os.listdir(tmp_path)) == sorted(os.path.basename(history_io.path_for(str(tmp_path), "shot", f))
                                                  for f in (4, 8))


def edited_box(f):
    """moving_block_box with its light 20 % brighter: the same shot after an edit."""
    import dataclasses
    sc = moving_block_box(f)
    sc.lights = [dataclasses.replace(l, strength=tuple(1.2 * c for c in l.strength)) for l in sc.lights]
    return sc


def test_a_history_file_of_an_edited_scene_is_not_used(tmp_path):
    """A folder still holding frame 3 of an earlier job: a chunk of the edited scene starting at 4
    warns, does not use the file, and warms up -- its frame 4 is that of a chunk without a folder.
    The unedited scene still uses it."""
    from restir_gi_core.chunk_plan import plan
    s = settings()
    render_chunks(plan("1-3", 3, 2), s, folder=str(tmp_path))
    said, asked = [], []

    def scene_at(f):
        asked.append(f)
        return edited_box(f)
    sc4 = edited_box(4)
    sc4.frame = 4
    r = HistoryCache().render_frame("shot", sc4, s, folder=str(tmp_path), warmup_frames=2, scene_at=scene_at,
                                    warn=said.append)
    assert len(said) == 1 and "different scene" in said[0], said
    assert asked == [3, 2, 3]        # frame 3 exported to check the file, then the warm-up frames 2 and 3
    cold = HistoryCache().render_frame("shot", sc4, s, warmup_frames=2, scene_at=edited_box)
    assert np.array_equal(r.passes["Combined"], cold.passes["Combined"])
    same = HistoryCache().render_frame("shot", frame(4), s, folder=str(tmp_path), warmup_frames=2,
                                       scene_at=moving_block_box, warn=said.append)
    assert len(said) == 1 and same.stats["reused_temporal"] > 0


def test_a_history_file_whose_frame_cannot_be_exported_is_a_warning():
    import tempfile
    s = settings()
    folder = tempfile.mkdtemp()
    HistoryCache().render_frame("shot", frame(1), s, folder=folder)
    said = []

    def broken(f):
        raise RuntimeError("no such object")
    cache = HistoryCache()
    assert cache.get("shot", frame(2), s, folder, said.append, scene_at=broken) is None
    assert len(said) == 1 and "could not be exported" in said[0] and len(cache) == 0


def test_keys_that_look_alike_get_their_own_files(tmp_path):
    from restir_gi_core import history_io
    s = settings()
    HistoryCache().render_frame(("Shot A", "View Layer"), frame(1), s, folder=str(tmp_path))
    assert history_io.path_for(str(tmp_path), ("Shot A", "View Layer"), 1) != \
        history_io.path_for(str(tmp_path), ("Shot_A", "View_Layer"), 1)
    assert history_io.load(str(tmp_path), ("Shot_A", "View_Layer"), 1, s) is None
    assert history_io.load(str(tmp_path), ("Shot A", "View Layer"), 1, s) is not None


def test_a_writer_keeps_its_last_frame_before_a_gap(tmp_path):
    """One process rendering frames 1-2 and then 5-6 (Blender's -f 1..2,5..6) keeps frame 2's file,
    which the chunk 3-4 needs (or its retry), and removes only the file of each frame just before."""
    import os
    from restir_gi_core import history_io
    s = settings()
    cache = HistoryCache()
    for f in (1, 2, 5, 6):
        cache.render_frame("shot", frame(f), s, folder=str(tmp_path), warmup_frames=1, scene_at=moving_block_box)
    assert sorted(os.listdir(tmp_path)) == sorted(os.path.basename(history_io.path_for(str(tmp_path), "shot", f))
                                                  for f in (2, 6))
