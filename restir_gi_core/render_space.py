"""Camera-relative rendering space: precision that does not depend on where the scene is.

float32 positions are coarse far from the world origin (spacing 0.002 at 2e4, 0.008 at 1e5): a
1 cm emitter's vertices snap to a few steps, and the ray-origin offsets, which grow with a point's
magnitude (geometry.offset_ray_origin), become as wide as thin walls.  Like pbrt-v4's default
"CameraWorld" render space and Unity HDRP's camera-relative rendering, the renderer works in world
axes with its origin near the camera: every object, light and camera transform is translated in
float64 before Scene.flatten composes it with the (object-space, small) vertices and converts to
float32 (reference: next_capabilities.md, section 3).  Only the "position" shading attribute, the
lighting signature and the history's bookkeeping see world coordinates again.

The origin is the camera position snapped to a grid whose cell is a power of two near 1024 camera
clip starts (clip start is the scale of the nearest detail the user expects to see).  So a scene
near the world origin renders exactly as in world space, and a moving camera keeps its origin --
and its ReSTIR history in the same space -- until it strays a whole cell away; then the origin
moves and the history is shifted into the new space (:func:`rebased_history`).
"""
from __future__ import annotations

import copy
import dataclasses

import numpy as np

from . import geometry as g
from .history import ChainState, History
from .path_record import POINT as PATH_POINT
from .restir_di import POINT as LIGHT_POINT, SURFACE as LIGHT_SURFACE
from .scene import FlatGeometry, Scene
from .tracer import Tracer

CELL_PER_CLIP_START = 1024.0


def cell_size(camera) -> float:
    """The origin grid's cell: the power of two nearest above 1024 clip starts (clip start clamped
    to [1e-6, 1e6], so a zero or absurd one still gives a usable grid)."""
    clip = float(getattr(camera, "clip_start", 0.1))
    clip = min(max(clip if np.isfinite(clip) else 0.1, 1e-6), 1e6)
    return float(2.0 ** np.ceil(np.log2(CELL_PER_CLIP_START * clip)))


def choose_origin(camera, previous=None) -> np.ndarray:
    """The render-space origin (world, float64 (3,)) for a frame seen by `camera`: `previous` (the
    history's) while the camera is within one cell of it on every axis, else the camera position
    rounded to the grid.  A camera with a non-finite position keeps the world origin (its rays are
    rejected later, as they were without this)."""
    pos = np.asarray(camera.matrix, np.float64)[:3, 3]
    if not np.isfinite(pos).all():
        return np.zeros(3)
    cell = cell_size(camera)
    if previous is not None:
        previous = np.asarray(previous, np.float64)
        if np.isfinite(previous).all() and np.max(np.abs(pos - previous)) <= cell:
            return previous.copy()
    return cell * np.round(pos / cell)


def _moved(m: np.ndarray, delta: np.ndarray) -> np.ndarray:
    out = np.array(m, np.float64, copy=True)
    out[:3, 3] += delta
    return out


def translated(scene: Scene, origin) -> Scene:
    """`scene` (whose coordinates are relative to scene.origin) seen from `origin` (world): a shallow
    copy whose instance, light and camera transforms are moved by scene.origin - origin in float64.
    Meshes, materials and images are shared; the input is not changed."""
    origin = np.asarray(origin, np.float64)
    delta = np.asarray(scene.origin, np.float64) - origin
    out = copy.copy(scene)
    out.origin = origin.copy()
    if out.world_instances is None:
        out.world_instances, out.world_lights = list(scene.instances), list(scene.lights)
    if not delta.any():
        return out
    out.instances = [dataclasses.replace(i, matrix=_moved(i.matrix, delta)) for i in scene.instances]
    out.lights = [dataclasses.replace(l, matrix=_moved(l.matrix, delta)) for l in scene.lights]
    if scene.camera is not None:
        out.camera = dataclasses.replace(scene.camera, matrix=_moved(scene.camera.matrix, delta))
    return out


def _shift32(p: np.ndarray, delta: np.ndarray, rows=None) -> np.ndarray:
    """float32 points p + delta (computed in float64), on every row or on the rows given."""
    out = np.array(p, copy=True)
    if rows is None:
        out[...] = (p.astype(np.float64) + delta).astype(p.dtype)
    else:
        out[rows] = (p[rows].astype(np.float64) + delta).astype(p.dtype)
    return out


def _shifted_geometry(geom: FlatGeometry, delta: np.ndarray) -> FlatGeometry:
    # No vertex table or digests: the BVH is built from v0..v2, and the moved triangles are not
    # bitwise those their digests stood for.
    out = dataclasses.replace(geom, v0=_shift32(geom.v0, delta), v1=_shift32(geom.v1, delta),
                              v2=_shift32(geom.v2, delta), vertices=None, indices=None, inst_vertices=None,
                              inst_digest=None, bounds=None, inst_content=None)
    if geom.inst_matrix is not None:
        m = geom.inst_matrix.copy()
        m[:, :3, 3] += delta
        out.inst_matrix = m
    out.__dict__.pop("_inst_inverse", None)     # shading's cached inverse belongs to the old matrices
    out.inst_content = None
    return out


def rebased_history(history: History, origin, threads=None) -> History:
    """The previous frame's history moved into the space of `origin` (world).  A new History: the
    caller's stays valid.  Its geometry is shifted and gets its own BVH; the stored points (G-buffer
    visible points, reservoir sample points and path records, ReSTIR DI's points on lights) move
    with it, directions and scale-free quantities stay.  The previous frame's render context is not
    carried over (as for a history read from disk): on this one frame, the canonical sample's L_o
    is not replayed in the previous scene and the previous frame's visibility ignores alpha."""
    origin = np.asarray(origin, np.float64)
    delta = np.asarray(history.origin, np.float64) - origin
    geom = _shifted_geometry(history.geom, delta)
    chains = []
    for ch in history.chains:
        recv = ch.gbuf.recv
        xv = _shift32(recv.xv, delta)
        # The visible points' error bounds grow with their new magnitude (geometry.point_error_bound)
        err = (recv.xv_err + g.gamma(7) * g.row_max(np.abs(xv))).astype(recv.xv_err.dtype)
        gbuf = dataclasses.replace(ch.gbuf, recv=dataclasses.replace(recv, xv=xv, xv_err=err))
        res = ch.temporal
        kind = res.path_kind
        res = dataclasses.replace(res, xs=_shift32(res.xs, delta, res.s_inst >= 0),
                                  path_pt=_shift32(res.path_pt, delta, kind == PATH_POINT))
        direct = ch.direct
        if direct is not None:
            on_light = (direct.kind == LIGHT_SURFACE) | (direct.kind == LIGHT_POINT)
            y = direct.y.copy()
            y[on_light] += delta
            direct = dataclasses.replace(direct, y=y)
        chains.append(ChainState(gbuf, res, ch.radius, direct, ch.direct_variance))
    camera = dataclasses.replace(history.camera, matrix=_moved(history.camera.matrix, delta))
    return dataclasses.replace(history, camera=camera, geom=geom, tracer=Tracer(geom, threads=threads),
                               chains=chains, context=None, origin=origin.copy())
