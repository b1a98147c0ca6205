"""What the material of a surface point is there: its BSDF lobes, its emission and its colour.

Every integrator stage asks this module, once per set of surface points, instead of indexing the
material table itself, so a material whose inputs vary over the surface gives each point its own
values.  Constant materials are looked up by material id (bsdf.MaterialTable).
"""
from __future__ import annotations

import numpy as np

from .bsdf import Lobes


def lobes(ctx, surf) -> Lobes:
    """The BSDF lobes at surface points (tracer.Surface); without the glossy stage, the diffuse
    albedo only."""
    return Lobes.of_materials(ctx.mt, surf.material, ctx.plan.glossy)


def emission(ctx, tri: np.ndarray, b1: np.ndarray, b2: np.ndarray) -> np.ndarray:
    """(N, 3) float32 emitted radiance at the points of barycentrics (b1, b2) on flat triangles tri
    (all valid)."""
    return np.take(ctx.mt.emission, np.take(ctx.geom.material, tri), axis=0)


def colour(ctx, tri: np.ndarray, b1: np.ndarray, b2: np.ndarray):
    """Diffuse colour, emission and 1 / colour (0 where the colour is 0) at the points of
    barycentrics (b1, b2) on flat triangles tri (-1: nothing was hit, all 0), float64: what the
    Diffuse passes divide by."""
    valid = (tri >= 0)[:, None]
    if ctx.geom.count == 0:
        z = np.zeros((len(tri), 3))
        return z, z, z
    mat = np.take(ctx.geom.material, np.maximum(tri, 0))
    col = np.take(ctx.mt.diffuse, mat, axis=0).astype(np.float64) * valid
    emitted = np.take(ctx.mt.emission, mat, axis=0).astype(np.float64) * valid
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = np.where(col > 0, 1 / np.where(col > 0, col, 1), 0)
    return col, emitted, inv
