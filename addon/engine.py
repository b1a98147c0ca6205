"""The RenderEngine: a thin facade over export (``export.py``) and the core renderer.

One frame: ``render()`` -> ``export_scene`` -> ``HISTORY.render_frame`` (the core's HistoryCache:
ReSTIR GI history, warm-up frames, ``core.render_frame`` with progressive ``update_result``) ->
passes written with ``foreach_set``.  Errors reach the user through ``report()`` and
``error_set()``; cancelling keeps the samples finished so far.
"""
from __future__ import annotations

import time
import traceback

import bpy
import numpy as np

from ._core import core
from .export import ExportCancelled, export_scene
from .passes import light_passes, register_passes
from .properties import to_render_settings

# Per-frame statistics of renders in this session, read by the batch renderer for stats.json.
FRAME_STATS: list = []
# ReSTIR GI history between the frames of an animation, kept at module level because Blender makes
# a new engine per frame unless Persistent Data is on.  Keyed by (scene, view layer).
HISTORY = core.HistoryCache()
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
            settings = to_render_settings(scene.restir_gi, w, h, film_transparent=scene.render.film_transparent,
                                          light_passes=bool(light_passes(depsgraph.view_layer)))
            settings.validate()
        except ValueError as e:
            self._fail(str(e))
            return

        hist_key = (scene.name, depsgraph.view_layer.name)
        props = scene.restir_gi
        warmed = []

        def scene_at(frame):
            """A preceding frame, exported for warm-up or to rebuild a history file's scene (Blender's
            frame is restored afterwards)."""
            warmed.append(frame)
            self.update_stats("", f"Frame {cs.frame}: exporting frame {frame} for its history")
            self.frame_set(frame, 0.0)
            return export_scene(depsgraph, camera_override=self.camera_override)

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
            folder = bpy.path.abspath(props.history_dir) if props.history_dir else None
            fr = HISTORY.render_frame(hist_key, cs, settings, folder=folder,
                                      warmup_frames=props.warmup_frames, scene_at=scene_at,
                                      warn=lambda m: self.report({"WARNING"}, f"ReSTIR GI: {m}"),
                                      on_sample=on_sample, should_cancel=self.should_cancel)
        except core.RenderError as e:
            self.end_result(result, cancel=True)
            self._fail(str(e))
            return
        except Exception as e:
            traceback.print_exc()
            self.end_result(result, cancel=True)
            self._fail(f"render failed: {e}")
            return
        finally:
            if warmed:
                self.frame_set(cs.frame, 0.0)
        write_passes(result, fr.passes)
        self.end_result(result)
        stats = dict(fr.stats)
        stats["export_seconds"] = export_seconds
        stats["cancelled"] = fr.cancelled
        FRAME_STATS.append(stats)
        # What the renderer found that the export did not (degenerate triangles, unusable lights).
        for msg in stats["warnings"][len(cs.warnings):]:
            self.report({"WARNING"}, msg)
        if stats["nonfinite"]:
            self.report({"WARNING"}, f"{stats['nonfinite']} non-finite samples were zeroed")
        self.update_stats("", f"Frame {cs.frame} | {fr.film.samples} samples | {stats['seconds']:.2f} s | "
                              f"effects: {', '.join(stats['effects']) or 'none'}")

    def should_cancel(self) -> bool:
        """Blender's Esc / cancel button (one place, so tests can simulate it)."""
        return self.test_break()

    def _fail(self, message: str):
        LAST_ERRORS.append(message)
        self.report({"ERROR"}, f"ReSTIR GI: {message}")
        self.error_set(f"ReSTIR GI: {message}")
