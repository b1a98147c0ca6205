"""The RenderEngine: a thin facade over export (``export.py``) and the core renderer.

One frame: ``render()`` -> ``export_scene`` -> ``core.render_frame`` (samples, with progressive
``update_result``) -> passes written with ``foreach_set``.  Errors reach the user through
``report()`` and ``error_set()``; cancelling keeps the samples finished so far.
"""
from __future__ import annotations

import time
import traceback

import bpy
import numpy as np

from ._core import core
from .export import ExportCancelled, export_scene
from .passes import register_passes
from .properties import to_render_settings

# Per-frame statistics of renders in this session, read by the batch renderer for stats.json.
FRAME_STATS: list = []
# ReSTIR GI history between the frames of an animation, kept at module level because Blender makes
# a new engine per frame unless Persistent Data is on.  Keyed by (scene, view layer); the history
# itself checks resolution, settings, frame continuity and camera before it is reused.
HISTORY: dict = {}
LAST_ERRORS: list = []   # messages of failed frames, for the batch renderer
REFRESH_SECONDS = 1.0


def write_passes(result, passes: dict, names=None):
    """Copy core passes (top row first) into a RenderResult (bottom row first)."""
    layer = result.layers[0]
    for rp in layer.passes:
        if names is not None and rp.name not in names:
            continue
        arr = passes.get(rp.name)
        if arr is None:
            continue
        img = np.ascontiguousarray(np.flipud(arr), dtype=np.float32)
        if img.shape[-1] != rp.channels:
            continue
        rp.rect.foreach_set(img.ravel())


class RestirGIRenderEngine(bpy.types.RenderEngine):
    bl_idname = "RESTIR_GI"
    bl_label = "ReSTIR GI"
    bl_use_preview = False
    bl_use_postprocess = True

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)

    def update_render_passes(self, scene=None, renderlayer=None):
        register_passes(self, scene, renderlayer)

    def render(self, depsgraph):
        scene = depsgraph.scene
        w, h = self.resolution_x, self.resolution_y
        t0 = time.perf_counter()
        try:
            self.update_stats("", "Exporting scene")
            cs = export_scene(depsgraph, camera_override=self.camera_override,
                              progress=lambda m: self.update_stats("", m), should_cancel=self.should_cancel)
        except ExportCancelled:
            return
        except core.RenderError as e:
            self._fail(str(e))
            return
        except Exception as e:  # a bug of ours: say so, with the trace in the console
            traceback.print_exc()
            self._fail(f"export failed: {e}")
            return
        export_seconds = time.perf_counter() - t0
        for msg in cs.warnings:
            self.report({"WARNING"}, msg)
        try:
            settings = to_render_settings(scene.restir_gi, w, h, film_transparent=scene.render.film_transparent)
            settings.validate()
        except ValueError as e:
            self._fail(str(e))
            return

        hist_key = (scene.name, depsgraph.view_layer.name)
        history = HISTORY.get(hist_key) if settings.integrator == "restir" else None
        props = scene.restir_gi
        if settings.integrator == "restir" and props.history_dir and history is None:
            from . import history_store
            history = history_store.load(props.history_dir, hist_key, cs.frame - 1, settings, self.report)
        if (settings.integrator == "restir" and settings.restir_temporal and props.warmup_frames > 0
                and not core.restir_gi.history_usable(history, settings, cs.frame, getattr(cs.camera, "name", ""))):
            history = self._warm_up(depsgraph, settings, cs.frame, props.warmup_frames)
            if history is False:
                return
            cs = export_scene(depsgraph, camera_override=self.camera_override)

        result = self.begin_result(0, 0, w, h, layer=depsgraph.view_layer.name)
        last = [time.perf_counter()]

        def on_sample(k, film):
            now = time.perf_counter()
            self.update_progress(k / settings.samples)
            self.update_stats("", f"Frame {cs.frame} | Sample {k}/{settings.samples}")
            if now - last[0] > REFRESH_SECONDS and k < settings.samples:
                write_passes(result, film.passes(), names={"Combined"})
                self.update_result(result)
                last[0] = now

        try:
            fr = core.render_frame(cs, settings, on_sample=on_sample, should_cancel=self.should_cancel,
                                   history=history)
        except core.RenderError as e:
            self.end_result(result, cancel=True)
            self._fail(str(e))
            return
        except Exception as e:
            traceback.print_exc()
            self.end_result(result, cancel=True)
            self._fail(f"render failed: {e}")
            return
        write_passes(result, fr.passes)
        self.end_result(result)
        if settings.integrator == "restir":
            if fr.history is not None:
                HISTORY[hist_key] = fr.history
                if props.history_dir:
                    from . import history_store
                    history_store.save(props.history_dir, hist_key, fr.history, self.report)
            else:
                HISTORY.pop(hist_key, None)
        stats = dict(fr.stats)
        stats["export_seconds"] = export_seconds
        stats["cancelled"] = fr.cancelled
        FRAME_STATS.append(stats)
        if stats["nonfinite"]:
            self.report({"WARNING"}, f"{stats['nonfinite']} non-finite samples were zeroed")
        self.update_stats("", f"Frame {cs.frame} | {fr.film.samples} samples | {stats['seconds']:.2f} s | "
                              f"effects: {', '.join(stats['effects']) or 'none'}")

    def _warm_up(self, depsgraph, settings, frame, count):
        """Render `count` frames before `frame` without output so temporal reuse has a history."""
        history = None
        for f in range(frame - count, frame):
            if self.should_cancel():
                self.frame_set(frame, 0.0)
                return False
            self.update_stats("", f"Warm-up frame {f} for frame {frame}")
            self.frame_set(f, 0.0)
            cs = export_scene(depsgraph, camera_override=self.camera_override)
            cs.frame = f
            history = core.render_frame(cs, settings, history=history, should_cancel=self.should_cancel).history
        self.frame_set(frame, 0.0)
        return history

    def should_cancel(self) -> bool:
        """Blender's Esc / cancel button (one place, so tests can simulate it)."""
        return self.test_break()

    def _fail(self, message: str):
        LAST_ERRORS.append(message)
        self.report({"ERROR"}, f"ReSTIR GI: {message}")
        self.error_set(f"ReSTIR GI: {message}")
