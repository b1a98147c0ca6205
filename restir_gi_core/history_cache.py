"""The one owner of ReSTIR GI history between the frames of an animation.

Blender makes a new render engine for every frame unless Persistent Data is on, so the history must
outlive engines: the add-on keeps one ``HistoryCache`` for the process, keyed by (scene, view layer).
For each frame, ``render_frame`` finds a usable history -- in memory, else in an optional folder on
disk (an interrupted render resumes; a farm chunk starts from the history the chunk before it left),
else by rendering warm-up frames (a single frame or a farm chunk starts with history) -- renders the frame, and keeps the frame's new history in place of the
old one, which it closes.  A frame that raises leaves the cache as it was, so the same frame can be
rendered again; a cancelled frame leaves no history (the next frame starts afresh).
"""
from __future__ import annotations

import os
from typing import Callable, Optional

from . import history_io
from .history import History
from .renderer import FrameResult, previous_context, render_frame


class HistoryCache:
    def __init__(self):
        self._entries: dict = {}
        self._saved: dict = {}     # key -> the history file this cache wrote last (removed by the next save)

    def __len__(self) -> int:
        return len(self._entries)

    def get(self, key, scene, settings, folder: Optional[str] = None,
            warn: Optional[Callable[[str], None]] = None, scene_at=None) -> Optional[History]:
        """A history usable for rendering `scene` with `settings` (History.usable_for), from memory or
        else from `folder`; None when there is none (or the settings do not reuse history).  With
        scene_at(f) (the Scene of frame f), a history read from disk gets its frame's render context
        back (renderer.previous_context), so reuse replays paths in that frame's scene as it does
        after a frame rendered here; a file whose frame does not match that scene (an earlier render
        of an edited scene left it) is not used, with a warning."""
        if settings.integrator != "restir" or not settings.restir_temporal:
            return None
        camera = scene.camera.name if scene.camera is not None else ""
        hist = self._entries.get(key)
        if hist is not None and not hist.closed and hist.usable_for(settings, scene.frame, camera):
            return hist
        if not folder:
            return None
        try:
            loaded = history_io.load(folder, key, scene.frame - 1, settings)
        except (OSError, ValueError, KeyError) as e:
            _say(warn, f"ignoring an unreadable history cache: {e}")
            return None
        if loaded is None:
            return None
        if not loaded.usable_for(settings, scene.frame, camera):
            loaded.close()
            return None
        if scene_at is not None:
            try:
                previous = scene_at(scene.frame - 1)
                previous.frame = scene.frame - 1
                loaded.context = previous_context(previous, settings, loaded)
            except Exception as e:       # the export of that frame failed: no reuse of the file
                loaded.close()
                _say(warn, f"ignoring the history cache of frame {scene.frame - 1}: its scene could not be "
                           f"exported ({e})")
                return None
            if loaded.context is None:
                loaded.close()
                _say(warn, f"ignoring the history cache of frame {scene.frame - 1}: it was saved from a "
                           "different scene (an earlier render of an edited file?)")
                return None
        self.put(key, loaded)
        return loaded

    def put(self, key, history: Optional[History], folder: Optional[str] = None,
            warn: Optional[Callable[[str], None]] = None):
        """Keep `history` (a frame's FrameResult.history) for the key's next frame, closing the one it
        replaces, and save it into `folder` if given.  None forgets the key."""
        old = self._entries.pop(key, None)
        if history is not None:
            self._entries[key] = history
        if old is not None and old is not history:
            old.close()
        if history is not None and folder:
            try:
                path = history_io.save(folder, key, history)
            except OSError as e:
                _say(warn, f"could not save the history cache: {e}")
                return
            # Keep one file per run of frames: this writer's file of the frame before goes; files other
            # processes wrote (the frame before a farm chunk, which a retry of the chunk reads again),
            # and this writer's last frame before a gap (another chunk starts after it), stay.
            previous = self._saved.get(key)
            self._saved[key] = path
            if previous is not None and previous == history_io.path_for(folder, key, history.frame - 1):
                try:
                    os.remove(previous)
                except OSError:
                    pass

    def close(self, key):
        """Forget the key's history and release it."""
        self.put(key, None)

    def clear(self):
        """Forget and release every history."""
        for key in list(self._entries):
            self.close(key)

    def render_frame(self, key, scene, settings, *, folder: Optional[str] = None, warmup_frames: int = 0,
                     scene_at: Optional[Callable[[int], object]] = None,
                     warn: Optional[Callable[[str], None]] = None, on_sample=None, should_cancel=None) -> FrameResult:
        """Render `scene` with the key's history, then keep the frame's own history for the next frame.

        Without a usable history, and with warmup_frames > 0, the frames before this one are rendered
        first without output: scene_at(f) gives the Scene of frame f (the add-on exports it at that
        frame).  folder: a directory that keeps the history on disk between runs.  warn(message)
        receives problems that do not stop the render (an unreadable or unwritable history cache)."""
        history = self.get(key, scene, settings, folder, warn, scene_at)
        if (history is None and warmup_frames > 0 and scene_at is not None and settings.integrator == "restir"
                and settings.restir_temporal):
            history = self._warm_up(key, scene.frame, settings, warmup_frames, scene_at, should_cancel)
        result = render_frame(scene, settings, on_sample=on_sample, should_cancel=should_cancel, history=history)
        self.put(key, result.history, folder, warn)
        return result

    def _warm_up(self, key, frame, settings, count, scene_at, should_cancel) -> Optional[History]:
        """Render the `count` frames before `frame`, each with the history of the one before; the cache
        holds each new history as it goes.  Cancelling stops the warm-up (the frame then renders as
        cancelled too)."""
        for f in range(frame - count, frame):
            if should_cancel is not None and should_cancel():
                break
            sc = scene_at(f)
            sc.frame = f
            previous = self._entries.get(key)
            r = render_frame(sc, settings, should_cancel=should_cancel, history=previous)
            self.put(key, r.history)
        return self._entries.get(key)


def _say(warn, message):
    if warn is not None:
        warn(message)
