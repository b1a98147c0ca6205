"""``python3 build.py benchmark --large-scene N``: per-frame overhead and memory on a scene of N
triangles, through the add-on's export as a render does.

The scene (issue 14's): a static displaced grid of about N triangles, a small sphere that moves
every frame, a sun and a camera, built in Blender (bpy) in memory.  Each frame is exported from the
evaluated depsgraph (addon/export.py) and rendered at 320x180 with ReSTIR GI, one chain, through
the history cache as the engine does.  Per frame: export seconds, flatten, BVH and scene-setup
seconds (the core's stage timer), their sum (the overhead: everything but the sampling itself), the
render seconds, and the process's peak resident memory after the frame (getrusage), next to the
resident memory before the first export (Blender's own, with the scene).  Several runs on freshly
built scenes: the frame-1 figure is their median, the later-frame one the median over every later
frame of every run (the worst is kept too); the peak is over all runs.
"""
from __future__ import annotations

import resource
import time

import numpy as np

import bpy
from restir_gi_core import HistoryCache, RenderSettings, memory
from restir_gi_core.scene import FLATTEN_CACHE
from restir_gi_core.tracer import STATIC_CACHE

from addon.export import export_scene

from .harness import ensure_addon


def _rss_gb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * resource.getpagesize() / 1e9


def build_scene(triangles: int):
    """A fresh Blender scene: a grid of about `triangles` triangles (quads, displaced by a sine
    pattern), a 0.3 m sphere moving 0.1 m per frame, a sun, a camera."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    ensure_addon()
    sc = bpy.context.scene
    n = max(int(round((triangles / 2) ** 0.5)), 1)
    x = np.linspace(-10, 10, n + 1)
    gx, gy = np.meshgrid(x, x)
    gz = 0.3 * np.sin(gx * 1.7) * np.cos(gy * 1.3)
    co = np.stack([gx, gy, gz], -1).reshape(-1, 3).astype(np.float32)
    i = (np.arange(n)[:, None] * (n + 1) + np.arange(n)[None, :]).ravel()
    quads = np.stack([i, i + 1, i + n + 2, i + n + 1], -1).astype(np.int32)
    me = bpy.data.meshes.new("grid")
    me.vertices.add(len(co))
    me.vertices.foreach_set("co", co.ravel())
    me.loops.add(quads.size)
    me.loops.foreach_set("vertex_index", quads.ravel())
    me.polygons.add(len(quads))
    me.polygons.foreach_set("loop_start", np.arange(0, quads.size, 4, dtype=np.int32))
    me.polygons.foreach_set("loop_total", np.full(len(quads), 4, np.int32))
    me.update()
    me.validate()
    sc.collection.objects.link(bpy.data.objects.new("grid", me))
    bpy.ops.mesh.primitive_uv_sphere_add(radius=0.3, location=(0, 0, 1))
    ball = bpy.context.active_object
    for f in range(1, 65):
        ball.location = (-3 + 0.1 * f, 0, 1)
        ball.keyframe_insert("location", frame=f)
    sun = bpy.data.objects.new("sun", bpy.data.lights.new("sun", "SUN"))
    sun.data.energy = 3
    sun.rotation_euler = (0.5, 0.3, 0)
    sc.collection.objects.link(sun)
    cam = bpy.data.objects.new("camera", bpy.data.cameras.new("camera"))
    cam.location = (0, -12, 6)
    cam.rotation_euler = (1.1, 0, 0)
    sc.collection.objects.link(cam)
    sc.camera = cam
    sc.render.engine = "RESTIR_GI"
    return sc, 2 * n * n + len(ball.data.polygons) * 2


def _thp_settings() -> dict:
    """The kernel's transparent-huge-page policy (what numpy's huge-page advice asks of it)."""
    out = {}
    for name in ("enabled", "defrag"):
        try:
            with open(f"/sys/kernel/mm/transparent_hugepage/{name}") as f:
                out[name] = f.read().strip()
        except OSError:
            out[name] = None
    return out


def run(triangles: int, frames: int = 4, repeats: int = 3, width: int = 320, height: int = 180,
        compare_huge_pages: bool = False) -> dict:
    """`repeats` runs of `frames` frames, each on a freshly built scene; the medians over the runs.
    compare_huge_pages: each run is followed by one with numpy's huge-page advice left on
    (restir_gi_core.memory off), reported apart under "numpy_huge_pages"."""
    if not compare_huge_pages:
        return _summary([_run_once(triangles, frames, width, height) for _ in range(max(repeats, 1))])
    ours, numpys = [], []
    try:
        for _ in range(max(repeats, 1)):
            memory.ENABLED = True
            ours.append(_run_once(triangles, frames, width, height))
            memory.ENABLED = False
            print("  (the same with numpy's huge-page advice)", flush=True)
            numpys.append(_run_once(triangles, frames, width, height))
    finally:
        memory.ENABLED = True
    out = _summary(ours)
    out["numpy_huge_pages"] = _summary(numpys)   # its peak RSS is the process's, so at least ours
    out["transparent_hugepage"] = _thp_settings()
    return out


def _summary(runs: list) -> dict:
    out = dict(runs[0])
    out["runs"] = runs
    frames = len(runs[0]["frames"])
    out["frame_1_overhead_seconds"] = float(np.median([r["frame_1_overhead_seconds"] for r in runs]))
    out["median_later_overhead_seconds"] = (float(np.median([r["overhead_seconds"] for run in runs
                                                              for r in run["frames"][1:]])) if frames > 1 else None)
    out["worst_later_overhead_seconds"] = (max(r["overhead_seconds"] for run in runs for r in run["frames"][1:])
                                           if frames > 1 else None)
    # The process's peak is cumulative: only the first run's is that of one render in a fresh
    # process; later runs add what the earlier ones left in Blender and Python's heaps.
    out["peak_rss_gb"] = runs[0]["peak_rss_gb"]
    out["peak_rss_gb_all_runs"] = max(r["peak_rss_gb"] for r in runs)
    out["repeats"] = len(runs)
    return out


def _run_once(triangles: int, frames: int, width: int, height: int) -> dict:
    t0 = time.perf_counter()
    sc, count = build_scene(triangles)
    built = time.perf_counter() - t0
    base = _rss_gb()
    cache = HistoryCache()
    s = RenderSettings(width, height, samples=1, max_bounces=1, integrator="restir")
    rows = []
    for f in range(1, frames + 1):
        sc.frame_set(f)
        t0 = time.perf_counter()
        core = export_scene(bpy.context.evaluated_depsgraph_get())
        export = time.perf_counter() - t0
        core.frame = f
        r = cache.render_frame("scale", core, s)
        st = r.stats["stages"]
        core_over = st.get("flatten", 0) + st.get("bvh_build", 0) + st.get("scene_setup", 0)
        rows.append({"frame": f, "export_seconds": export, "flatten_seconds": st.get("flatten", 0),
                     "bvh_seconds": st.get("bvh_build", 0), "scene_setup_seconds": st.get("scene_setup", 0),
                     "overhead_seconds": export + core_over,
                     "render_seconds": r.stats["render_seconds"] - st.get("scene_setup", 0),
                     "static_bvh_reused": r.stats["bvh_static_reused"],
                     "peak_rss_gb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6,
                     "rss_gb": _rss_gb()})
        print(f"frame {f}: export {export:.2f} s, flatten {st.get('flatten', 0):.2f} s, BVH {st.get('bvh_build', 0):.2f} s, "
              f"setup {st.get('scene_setup', 0):.2f} s -> overhead {rows[-1]['overhead_seconds']:.2f} s; render "
              f"{rows[-1]['render_seconds']:.2f} s; peak RSS {rows[-1]['peak_rss_gb']:.2f} GB", flush=True)
    cache.clear()
    STATIC_CACHE.clear()
    FLATTEN_CACHE.clear()
    later = [r["overhead_seconds"] for r in rows[1:]]
    return {"triangles": int(count), "resolution": [width, height], "scene_build_seconds": built,
            "rss_before_first_frame_gb": base, "frames": rows,
            "frame_1_overhead_seconds": rows[0]["overhead_seconds"],
            "median_later_overhead_seconds": float(np.median(later)) if later else None,
            "peak_rss_gb": max(r["peak_rss_gb"] for r in rows)}
