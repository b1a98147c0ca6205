"""What the material of a surface point is there: its BSDF lobes, its emission and its colour.

Every integrator stage asks this module, once per set of surface points, instead of indexing the
material table itself, so a material whose inputs vary over the surface (textures: nodes.Expr in
bsdf.MaterialTable.textured) gives each point its own values.  Constant materials are looked up by
material id; textured ones are evaluated at their points, grouped by material.
"""
from __future__ import annotations

import numpy as np

from . import geometry as g
from . import layering
from . import nodes
from .bsdf import Lobes
from .closures import DEFAULTS
from .nodes import Expr
from .tracer import Surface, barycentric_point


def _groups(mt, mat: np.ndarray):
    """(material id, rows) of the textured materials among mat."""
    if not mt.textured:
        return []
    textured = np.zeros(len(mt.emission), bool)
    textured[list(mt.textured)] = True
    rows = np.flatnonzero(textured[mat])
    if len(rows) == 0:
        return []
    order = rows[np.argsort(mat[rows], kind="stable")]
    ids, starts = np.unique(mat[order], return_index=True)
    return [(int(m), r) for m, r in zip(ids, np.split(order, starts[1:]))]


def _instance_inverse(geom) -> np.ndarray:
    """Each instance's world-to-object matrix (I, 4, 4) float64, computed once per geometry."""
    inv = geom.__dict__.get("_inst_inverse")
    if inv is None:
        m = geom.inst_matrix if geom.inst_matrix is not None else np.eye(4)[None]
        with np.errstate(all="ignore"):
            inv = np.linalg.pinv(m)
        inv = geom.__dict__["_inst_inverse"] = np.where(np.isfinite(inv), inv, 0)
    return inv


def _interpolate(corners: np.ndarray, b0, b1, b2) -> np.ndarray:
    return (b0[:, None] * corners[:, 0] + b1[:, None] * corners[:, 1] + b2[:, None] * corners[:, 2]).astype(np.float32)


def _bump_steps(geom, tri, p):
    """Barycentric steps (d1, d2) along the triangle's edges e1, e2 for Bump's finite differences:
    1/4096 of the triangle's size, and at least 1024 float32 spacings of the position."""
    e1 = np.take(geom.v1, tri, axis=0) - np.take(geom.v0, tri, axis=0)
    e2 = np.take(geom.v2, tri, axis=0) - np.take(geom.v0, tri, axis=0)
    size = np.sqrt(np.take(geom.area, tri)).astype(np.float32)
    spacing = np.spacing(np.abs(p).max(axis=1).astype(np.float32))
    step = np.maximum(size * np.float32(2 ** -12), spacing * np.float32(1024))
    l1, l2 = np.sqrt(g.dot(e1, e1)), np.sqrt(g.dot(e2, e2))
    one = np.float32(1)
    return step / np.where(l1 > 0, l1, one), step / np.where(l2 > 0, l2, one), e1, e2


def points(ctx, tri: np.ndarray, b1: np.ndarray, b2: np.ndarray, p=None, n=None, facing=None) -> nodes.Points:
    """The shading points at barycentrics (b1, b2) of flat triangles tri, for node evaluation; p and
    n (world position and shading normal) when the caller has them; facing (+-1): the side the
    normals are on (Cycles flips them on back faces)."""
    geom = ctx.geom
    b1 = np.asarray(b1, np.float32)
    b2 = np.asarray(b2, np.float32)
    b0 = np.float32(1) - b1 - b2
    pos = p if p is not None else barycentric_point(geom, tri, b1, b2)[0]
    normal = n if n is not None else (lambda: Surface.at(geom, tri, b1, b2).ns)

    def uv(name):
        def f():
            c = np.take(geom.uv[name], tri, axis=0) if name in geom.uv else np.zeros((len(tri), 3, 2), np.float32)
            out = np.zeros((len(tri), 3), np.float32)
            out[:, :2] = b0[:, None] * c[:, 0] + b1[:, None] * c[:, 1] + b2[:, None] * c[:, 2]
            return out
        return f

    inst = np.take(geom.instance, tri)

    def object_position():
        inv = np.take(_instance_inverse(geom), inst, axis=0)
        return (np.einsum("nij,nj->ni", inv[:, :3, :3], pos.astype(np.float64)) + inv[:, :3, 3]).astype(np.float32)

    def generated():
        ts = np.take(geom.inst_texspace, inst, axis=0)
        return ((at.attribute("object") - ts[:, 0]) / (2 * ts[:, 1]) + 0.5).astype(np.float32)

    def object_normal():
        m = np.take(geom.inst_matrix, inst, axis=0)[:, :3, :3]
        nn = at.attribute("normal").astype(np.float64)
        return g.safe_normalize(np.einsum("nji,nj->ni", m, nn)).astype(np.float32)

    def normal_matrix():
        inv = np.take(_instance_inverse(geom), inst, axis=0)[:, :3, :3]
        return np.swapaxes(inv, 1, 2).astype(np.float32)

    def tangent(name):
        return lambda: _interpolate(np.take(geom.tangent[name], tri, axis=0), b0, b1, b2)

    def tangent_sign(name):
        def f():
            c = np.take(geom.tangent_sign[name], tri, axis=0)
            return (b0 * c[:, 0] + b1 * c[:, 1] + b2 * c[:, 2]).astype(np.float32)
        return f

    def smooth_normal():
        return _interpolate(np.take(geom.corner_normals, tri, axis=0), b0, b1, b2)

    attrs = {f"uv:{name}": uv(name) for name in geom.uv}
    origin = getattr(ctx, "origin", None)

    def world_position():
        # What textures read is the world position; the renderer's points are camera-relative
        # (render_space.py).
        return (np.asarray(pos, np.float64) + origin).astype(np.float32)
    world = pos if origin is None or not np.any(origin) else world_position
    attrs.update({"position": world, "render_position": pos, "normal": normal, "object": object_position, "generated": generated,
                  "object_normal": object_normal, "normal_matrix": normal_matrix, "smooth_normal": smooth_normal,
                  "facing": facing if facing is not None else np.ones(len(tri), np.float32)})
    for name in geom.tangent:
        attrs[f"tangent:{name}"] = tangent(name)
        attrs[f"tangent_sign:{name}"] = tangent_sign(name)
    steps = {}

    def step(k):
        if not steps:
            steps["d"] = _bump_steps(geom, tri, np.asarray(at.attribute("position")))
        d1, d2, e1, e2 = steps["d"]
        return g.scale(e1, d1) if k == 0 else g.scale(e2, d2)

    def shifted(k):
        d1, d2 = steps["d"][:2] if steps else _bump_steps(geom, tri, np.asarray(at.attribute("position")))[:2]
        dp = step(k)
        return points(ctx, tri, b1 + d1 if k == 0 else b1, b2 + d2 if k == 1 else b2,
                      (np.asarray(at.attribute("render_position")) + dp).astype(np.float32), at.attribute("normal"), facing)
    attrs["dPdx"] = lambda: step(0)
    attrs["dPdy"] = lambda: step(1)
    at = nodes.Points(len(tri), attrs, geom.images, shifted)
    return at


def ensure_valid_specular_reflection(ng: np.ndarray, i: np.ndarray, n: np.ndarray) -> np.ndarray:
    """Cycles' ensure_valid_specular_reflection (closure/bsdf_util.h): n, raised towards ng just
    enough that the mirror reflection of i is at least min(0.9 cos, 0.01) above the surface.  All
    unit (N, 3), ng and n on the side of i."""
    ng, i, n = (np.asarray(a, np.float64) for a in (ng, i, n))
    r = 2 * g.dot(n, i)[:, None] * n - i
    iz = g.dot(i, ng)
    threshold = np.minimum(0.9 * iz, 0.01)
    ok = g.dot(ng, r) >= threshold
    x = n - g.dot(n, ng)[:, None] * ng
    xl = np.sqrt(g.dot(x, x))
    x = np.where((xl > 0)[:, None], x / np.where(xl > 0, xl, 1)[:, None], n)
    ix = g.dot(i, x)
    a = ix * ix + iz * iz
    b = 2 * (a + iz * threshold)
    c = (threshold + iz) ** 2
    disc = np.sqrt(np.maximum(b * b - 4 * a * c, 0))
    with np.errstate(divide="ignore", invalid="ignore"):
        nz2 = np.where(ix < 0, 0.25 * (b + disc) / a, 0.25 * (b - disc) / a)
    nz2 = np.where(a > 0, nz2, 1)
    out = np.sqrt(np.maximum(1 - nz2, 0))[:, None] * x + np.sqrt(np.maximum(nz2, 0))[:, None] * ng
    return np.where(ok[:, None], n, out).astype(np.float32)


def surface(ctx, hits, idx, wo: np.ndarray) -> Surface:
    """The surface at hits[idx] as the materials shade it, seen from directions wo: the tracer's
    geometry, with the shading normal of materials whose Normal input is linked (Normal Map, Bump)
    evaluated there (Surface.ns_base, ns_spec, detail)."""
    surf = ctx.tracer.surface(hits, idx)
    if not ctx.plan.surface_detail:
        return surf
    groups = [(m, rows) for m, rows in _groups(ctx.mt, surf.material) if "normal" in ctx.mt.textured[m]]
    if not groups:
        return surf
    n = len(surf.tri)
    one = np.float32(1)
    facing = np.where(g.dot(surf.ng, wo) < 0, -one, one)
    ng_f = g.scale(surf.ng, facing)
    base = g.scale(surf.ns, np.where(g.dot(surf.ns, ng_f) < 0, -one, one))
    ns, ns_spec = surf.ns.copy(), surf.ns.copy()
    ns_base = surf.ns.copy()
    detail = np.zeros(n, bool)
    for m, rows in groups:
        at = points(ctx, surf.tri[rows], surf.b1[rows], surf.b2[rows], np.take(surf.p, rows, axis=0),
                    g.scale(np.take(surf.ns, rows, axis=0), facing[rows]), facing[rows])
        nn = g.safe_normalize(nodes.evaluate(ctx.mt.textured[m]["normal"], at)).astype(np.float32)
        ngr, wor = np.take(ng_f, rows, axis=0), np.take(wo, rows, axis=0)
        g.put_rows(ns, rows, nn)
        g.put_rows(ns_spec, rows, ensure_valid_specular_reflection(ngr, wor, nn))
        g.put_rows(ns_base, rows, np.take(base, rows, axis=0))
        detail[rows] = True
    surf.ns, surf.ns_base, surf.ns_spec, surf.detail = ns, ns_base, ns_spec, detail
    return surf


def shading_frame(surf: Surface, wo: np.ndarray, basis: bool = True):
    """Flip normals to the side of wo (two-sided surfaces) and build the local frame around ns
    (basis=False: t, b = None, for Lambertian-only work that needs only cosines)."""
    one = np.float32(1)
    ng = g.scale(surf.ng, np.where(g.dot(surf.ng, wo) < 0, -one, one))
    flip = np.where(g.dot(surf.ns, ng) < 0, -one, one)
    if surf.detail is not None:     # a mapped normal is already on the side of wo (shading.surface)
        flip = np.where(surf.detail, one, flip)
    ns = g.scale(surf.ns, flip)
    if not basis:
        return ng, ns, None, None
    t, b = g.orthonormal_basis(ns)
    return ng, ns, t, b


def _inputs(closure, at, cache, n):
    """A closure's weight and inputs at the points: constants as they are, expressions evaluated."""
    def val(v):
        return nodes.evaluate(v, at, cache) if isinstance(v, Expr) else v
    return val(closure.weight), {k: val(closure.param(k)) for k in DEFAULTS[closure.kind]}


def lobes(ctx, surf, wo=None, after_diffuse=None, blur=None) -> Lobes:
    """The BSDF lobes at surface points (tracer.Surface) seen from directions wo (None: along the
    shading normal, for what does not depend on the view); without the glossy stage, the diffuse
    weight only.  after_diffuse (N,) bool: the path's last bounce was diffuse, where Cycles' caustics
    switches (settings.caustics_*) drop reflective / refractive lobes; blur (N,): Filter Glossy's
    minimum microfacet alpha per point (Cycles' bsdf_blur), or None."""
    glossy = ctx.plan.glossy
    mt = ctx.mt
    n = len(surf.tri)
    lob = Lobes.zeros(n, mt.slots if glossy else 0, glossy)
    if n == 0:
        return lob
    mat = surf.material
    if wo is None:
        back = np.zeros(n, bool)
        cos_v = np.ones(n)
    else:
        wo = np.asarray(wo, np.float32)
        back = g.dot(surf.ng, wo) < 0
        nrm = surf.ns if surf.ns_spec is None else np.where(surf.detail[:, None], surf.ns_spec, surf.ns)
        cos_v = np.abs(g.dot(nrm, wo)).astype(np.float64)
    order = np.argsort(mat, kind="stable")
    ids, starts = np.unique(mat[order], return_index=True)
    for m, rows in zip(ids.tolist(), np.split(order, starts[1:])):
        cs = mt.closures[m]
        if not mt.varying[m] and all(c.kind == "diffuse" for c in cs):
            # Constant Lambertian materials (the common case): one weight for all their points.
            w = sum(np.asarray(c.weight, np.float64) * np.maximum(np.asarray(c.param("color"), np.float64), 0)
                    for c in cs) if cs else np.zeros(3)
            lob.diffuse[rows] = np.broadcast_to(np.asarray(w, np.float32), (len(rows), 3))
            if glossy:
                lob.sw_diffuse[rows] = np.float32(np.mean(w))
            continue
        at = None
        if mt.varying[m]:
            ns = surf.ns if surf.ns_base is None else np.where(surf.detail[:, None], surf.ns_base, surf.ns)
            at = points(ctx, surf.tri[rows], surf.b1[rows], surf.b2[rows], np.take(surf.p, rows, axis=0),
                        np.take(ns, rows, axis=0))
        cache = {}
        inputs = [_inputs(c, at, cache, len(rows)) for c in cs]
        for part, caustics in _caustics_groups(ctx.settings, after_diffuse, rows):
            built = layering.Built(len(rows[part]))
            for c, (weight, values) in zip(cs, inputs):
                if c.kind != "diffuse" and not glossy:
                    continue
                if not isinstance(part, slice):
                    weight, values = _rows_of(weight, part, rows), {k: _rows_of(v, part, rows) for k, v in values.items()}
                layering.build(c, values, weight, cos_v[rows[part]], back[rows[part]], built, caustics)
            built.into(lob, rows[part])
    if blur is not None and lob.mf is not None:
        lob.mf.alpha = np.maximum(lob.mf.alpha, np.asarray(blur, np.float32)[:, None])
    return lob


def _caustics_groups(settings, after_diffuse, rows):
    """(index into rows, (reflective, refractive) lobes kept) for the rows' paths."""
    keep = (settings.caustics_reflective, settings.caustics_refractive)
    if after_diffuse is None or all(keep):
        return [(slice(None), (True, True))]
    flag = after_diffuse[rows]
    out = [(np.flatnonzero(~flag), (True, True)), (np.flatnonzero(flag), keep)]
    return [(i, k) for i, k in out if len(i)]


def _rows_of(v, part, rows):
    """An evaluated input restricted to rows[part] (constants stay as they are)."""
    if isinstance(v, np.ndarray) and v.ndim >= 1 and len(v) == len(rows):
        return v[part]
    return v


def _colour_input(ctx, name: str, table: np.ndarray, tri, b1, b2) -> np.ndarray:
    """(N, 3) float32 non-negative colour input `name` of the materials at the points of barycentrics
    (b1, b2) on flat triangles tri: the table's constant, or the expression where textured."""
    mat = np.take(ctx.geom.material, tri)
    out = np.take(table, mat, axis=0)
    for m, rows in _groups(ctx.mt, mat):
        e = ctx.mt.textured[m].get(name)
        if e is not None:
            out[rows] = np.maximum(nodes.evaluate(e, points(ctx, tri[rows], b1[rows], b2[rows])), 0)
    return out


def emission(ctx, tri: np.ndarray, b1: np.ndarray, b2: np.ndarray) -> np.ndarray:
    """(N, 3) float32 emitted radiance at the points of barycentrics (b1, b2) on flat triangles tri
    (all valid)."""
    return _colour_input(ctx, "emission", ctx.mt.emission, tri, b1, b2)


def transparency(ctx, tri: np.ndarray, b1: np.ndarray, b2: np.ndarray) -> np.ndarray:
    """(N, 3) float32 weight of the Transparent BSDF at the points of barycentrics (b1, b2) on flat
    triangles tri (all valid): the fraction of light that passes straight through."""
    return _colour_input(ctx, "transparency", ctx.mt.transparency, tri, b1, b2)


def colour(ctx, tri: np.ndarray, b1: np.ndarray, b2: np.ndarray):
    """Diffuse colour, emission and 1 / colour (0 where the colour is 0) at the points of
    barycentrics (b1, b2) on flat triangles tri (-1: nothing was hit, all 0), float64: what the
    Diffuse passes divide by."""
    valid = (tri >= 0)[:, None]
    if ctx.geom.count == 0:
        z = np.zeros((len(tri), 3))
        return z, z, z
    t = np.maximum(tri, 0)
    # The diffuse weight the closures leave (Cycles' DiffCol), seen along the normal.
    col = lobes(ctx, Surface.at(ctx.geom, t, b1, b2)).diffuse
    col = col.astype(np.float64) * valid
    emitted = emission(ctx, t, b1, b2).astype(np.float64) * valid
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = np.where(col > 0, 1 / np.where(col > 0, col, 1), 0)
    return col, emitted, inv
