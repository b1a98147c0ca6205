"""What the material of a surface point is there: its BSDF lobes, its emission and its colour.

Every integrator stage asks this module, once per set of surface points, instead of indexing the
material table itself, so a material whose inputs vary over the surface (textures: nodes.Expr in
bsdf.MaterialTable.textured) gives each point its own values.  Constant materials are looked up by
material id; textured ones are evaluated at their points, grouped by material.
"""
from __future__ import annotations

import numpy as np

from . import nodes
from . import sampling as s
from .bsdf import Lobes, lobe_choice
from .tracer import barycentric_point


def _groups(mt, mat: np.ndarray):
    """(material id, rows) of the textured materials among mat."""
    if not mt.textured:
        return []
    textured = np.zeros(len(mt.diffuse), bool)
    textured[list(mt.textured)] = True
    rows = np.flatnonzero(textured[mat])
    if len(rows) == 0:
        return []
    order = rows[np.argsort(mat[rows], kind="stable")]
    ids, starts = np.unique(mat[order], return_index=True)
    return [(int(m), r) for m, r in zip(ids, np.split(order, starts[1:]))]


def points(ctx, tri: np.ndarray, b1: np.ndarray, b2: np.ndarray, p=None, n=None) -> nodes.Points:
    """The shading points at barycentrics (b1, b2) of flat triangles tri, for node evaluation; p and
    n (world position and shading normal) when the caller has them."""
    geom = ctx.geom
    b1 = np.asarray(b1, np.float32)
    b2 = np.asarray(b2, np.float32)
    b0 = np.float32(1) - b1 - b2

    def uv(name):
        def f():
            c = np.take(geom.uv[name], tri, axis=0) if name in geom.uv else np.zeros((len(tri), 3, 2), np.float32)
            out = np.zeros((len(tri), 3), np.float32)
            out[:, :2] = b0[:, None] * c[:, 0] + b1[:, None] * c[:, 1] + b2[:, None] * c[:, 2]
            return out
        return f
    attrs = {f"uv:{name}": uv(name) for name in geom.uv}
    attrs["position"] = p if p is not None else (lambda: barycentric_point(geom, tri, b1, b2)[0])
    if n is not None:
        attrs["normal"] = n
    return nodes.Points(len(tri), attrs, geom.images)


def lobes(ctx, surf) -> Lobes:
    """The BSDF lobes at surface points (tracer.Surface); without the glossy stage, the diffuse
    albedo only."""
    glossy = ctx.plan.glossy
    lob = Lobes.of_materials(ctx.mt, surf.material, glossy)
    for m, rows in _groups(ctx.mt, surf.material):
        inputs = ctx.mt.textured[m]
        at = points(ctx, surf.tri[rows], surf.b1[rows], surf.b2[rows], np.take(surf.p, rows, axis=0),
                    np.take(surf.ns, rows, axis=0))
        cache = {}
        if "diffuse" in inputs:
            lob.diffuse[rows] = np.clip(nodes.evaluate(inputs["diffuse"], at, cache), 0, 1)
        if not glossy:
            continue
        if "specular" in inputs:
            lob.specular[rows] = np.clip(nodes.evaluate(inputs["specular"], at, cache), 0, 1)
        if "roughness" in inputs:
            lob.alpha[rows] = s.ggx_alpha(np.clip(nodes.evaluate(inputs["roughness"], at, cache), 0, 1))
        spec = np.take(lob.specular, rows, axis=0)
        has = ((spec.max(axis=1) > 0) & (ctx.mt.has_spec[m] > 0)).astype(np.float32)
        lob.has_spec[rows] = has
        lob.p_spec[rows] = lobe_choice(np.take(lob.diffuse, rows, axis=0), spec, has)
    return lob


def emission(ctx, tri: np.ndarray, b1: np.ndarray, b2: np.ndarray) -> np.ndarray:
    """(N, 3) float32 emitted radiance at the points of barycentrics (b1, b2) on flat triangles tri
    (all valid)."""
    mat = np.take(ctx.geom.material, tri)
    em = np.take(ctx.mt.emission, mat, axis=0)
    for m, rows in _groups(ctx.mt, mat):
        e = ctx.mt.textured[m].get("emission")
        if e is not None:
            em[rows] = np.maximum(nodes.evaluate(e, points(ctx, tri[rows], b1[rows], b2[rows])), 0)
    return em


def colour(ctx, tri: np.ndarray, b1: np.ndarray, b2: np.ndarray):
    """Diffuse colour, emission and 1 / colour (0 where the colour is 0) at the points of
    barycentrics (b1, b2) on flat triangles tri (-1: nothing was hit, all 0), float64: what the
    Diffuse passes divide by."""
    valid = (tri >= 0)[:, None]
    if ctx.geom.count == 0:
        z = np.zeros((len(tri), 3))
        return z, z, z
    t = np.maximum(tri, 0)
    mat = np.take(ctx.geom.material, t)
    col = np.take(ctx.mt.diffuse, mat, axis=0)
    for m, rows in _groups(ctx.mt, mat):
        e = ctx.mt.textured[m].get("diffuse")
        if e is not None:
            col[rows] = np.clip(nodes.evaluate(e, points(ctx, t[rows], b1[rows], b2[rows])), 0, 1)
    col = col.astype(np.float64) * valid
    emitted = emission(ctx, t, b1, b2).astype(np.float64) * valid
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = np.where(col > 0, 1 / np.where(col > 0, col, 1), 0)
    return col, emitted, inv
