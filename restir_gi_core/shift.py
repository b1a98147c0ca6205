"""The reconnection shift of ReSTIR GI: what a sample (x_s, L_o) is worth at a receiver, the Jacobian
of moving it from one receiver to another, and whether a receiver sees it.

A shift moves a sample from one receiver (a pixel's visible point x_v in some frame, gbuffer.Receivers)
to another by reconnecting to the same x_s (Ouyang et al. 2021, Eq. 11).  Everything here runs in
float32 up to the Jacobian term: the difference of two float32 points is correctly rounded, so a
connection vector keeps 24 bits relative to its own length however close the points are.
"""
from __future__ import annotations

import numpy as np

from . import bsdf
from . import geometry as g
from . import shading
from .gbuffer import Receivers
from .tracer import SHADOW_EPSILON
from .transparency import transmittance

# p_hat = |f cos * L_o|, the Euclidean norm of the RGB contribution.  Among scalar pdfs for an RGB
# integrand, the one proportional to its norm minimises the sum of the three channels' variances
# (minimising sum_c int f_c^2 / p over pdfs p gives p ~ sqrt(sum_c f_c^2): Cauchy-Schwarz).
# lum(L_o) * lum(f cos), the paper's Eq. 9 in luminance, weighs blue at 0.07 and red at 0.21: a
# sample coloured away from green wins rarely and then with a large W (a red wall's light on a white
# wall comes as red speckles), and it keeps light a receiver absorbs (green on a red wall) in p_hat.
# No floor on either factor: p_hat > 0 wherever the contribution is, which is all unbiasedness asks
# (a floor on f cos would make grazing samples with pdf ~ cos win with unbounded W; a floor on L_o
# lets zero-radiance samples win, which turn into fireflies once a replay gives them radiance).
J_MIN, J_MAX = 0.1, 10.0   # reconnection Jacobians outside this range are rejected (both directions)
ROUGH_ENOUGH = 0.5     # x_s roughness needed to reconnect (RTXDI minSecondaryRoughness): Lambertian L_o


def rough_enough(lobes) -> np.ndarray:
    """(N,) bool: shading points whose reflected light does not depend on the direction it is seen
    from, so a reconnection onto them is a valid shift: no microfacet lobe or only rough ones, and
    nothing that refracts (ReSTIR GI never reconnects onto glass: its light is a specular chain)."""
    return lobes.roughness_at_least(ROUGH_ENOUGH) & ~lobes.transmissive()


def rgb_norm(c0, c1, c2) -> np.ndarray:
    """(N,) float64 Euclidean norm of RGB given as three (N,) columns: the target's scalar (above)."""
    c0, c1, c2 = (np.asarray(c, np.float64) for c in (c0, c1, c2))
    return np.sqrt(c0 * c0 + c1 * c1 + c2 * c2)


def reconnection(recv: Receivers, xs: np.ndarray, Lo: np.ndarray, glossy: bool, radiance_only: bool = False,
                 ns: np.ndarray | None = None, want_fcos: bool = True):
    """p_hat of samples (xs, Lo) at receivers, without visibility (see target), f*cos (RGB, zero where
    p_hat is; None unless want_fcos) and the receiver's half of the reconnection Jacobian, cos phi /
    d^2 at x_s (0 where grazing, back-facing or without ns); one connection vector serves all three.
    f*cos is formed channel by channel (the resampling passes need only p_hat).  Lo: (N, 3) RGB."""
    # float32 throughout (the difference of two float32 points is correctly rounded, so d keeps 24
    # bits relative to its own length however close the points); float64 from the Jacobian term on.
    one = np.float32(1)
    xs = np.asarray(xs, np.float32)
    d = xs - recv.xv
    d2 = g.dot(d, d)
    dist = np.sqrt(d2)
    wi = g.scale(d, one / np.where(dist > 0, dist, one))
    # f*cos: Cycles' eval (bsdf.evaluate's value already holds the cosine).
    if glossy:
        wi_l = g.to_local(wi, recv.t, recv.b, recv.ns)
        f, _ = bsdf.evaluate(recv.lobes, recv.wo_local, wi_l, glossy)
        cos_i = wi_l[:, 2]
        fc = [f[:, k] for k in range(3)]
    else:   # Lambertian only: the cosine is all the frame is needed for (Receivers.take lean)
        cos_i = g.dot(wi, recv.ns)
        # bsdf.evaluate_diffuse's value, channel by channel and without its pdf
        lobe = bsdf.diffuse_lobe(cos_i)
        albedo = recv.lobes.diffuse
        fc = [albedo[:, k] * lobe for k in range(3)]
    ok = recv.valid & (dist > 0) & (g.dot(wi, recv.ng) > 0) & (cos_i > 0)
    if ns is not None:
        cos_s = -g.dot(wi, np.asarray(ns, np.float32))      # at x_s, towards the receiver
        ok &= cos_s > 0
        d2_64 = d2.astype(np.float64)
        with np.errstate(divide="ignore", invalid="ignore"):
            term = np.where((d2_64 > 0) & (cos_s > 0), cos_s / np.where(d2_64 > 0, d2_64, 1), 0.0)
    else:
        term = np.zeros(len(d2))
    Lc = [Lo[:, k] for k in range(3)]
    p = rgb_norm(*Lc) if radiance_only else rgb_norm(*(fc[k] * Lc[k] for k in range(3)))
    p = np.where(ok & np.isfinite(p), p, 0.0)
    fcos = None
    if want_fcos:
        fcos = np.empty((len(p), 3))
        for k in range(3):
            np.multiply(fc[k], ok, out=fcos[:, k])
    return p, fcos, term


def target(recv: Receivers, xs: np.ndarray, Lo: np.ndarray, glossy: bool, radiance_only: bool = False,
           ns: np.ndarray | None = None):
    """p_hat of samples (xs, Lo) at receivers, without visibility; also returns f*cos (RGB).

    Default: p_hat = |f cos * L_o| (the paper's Eq. 9, f cos L_o, as the norm of its RGB: see the
    module's constants); radiance_only gives the paper's Eq. 10, p_hat = |L_o|.  Zero outside the
    receiver's hemisphere, for invalid rows, and (given the sample's oriented normal ns) for
    receivers behind x_s: L_o belongs to one side.
    """
    p, fcos, _term = reconnection(recv, xs, Lo, glossy, radiance_only, ns)
    return p, fcos


def jacobian_from_terms(num, den, area_ratio=None) -> np.ndarray:
    """|J| of the reconnection shift from the receiver with term `den` to the one with term `num`
    (the terms reconnection returns), paper Eq. 11:

        J = (cos phi_dst / d_dst^2) / (cos phi_src / d_src^2)   [x (A_dst / A_src) if x_s moved]

    phi is the angle at x_s between its oriented geometric normal and the direction to the receiver.
    It multiplies the reused contribution weight (W_dst = W_src * J).  0 where undefined (grazing,
    back-facing, degenerate)."""
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        J = np.where(den > 0, num / np.where(den > 0, den, 1), 0.0)
    if area_ratio is not None:
        J = J * area_ratio
    return np.where(np.isfinite(J) & (J > 0), J, 0.0)


def jacobian_ok(J: np.ndarray) -> np.ndarray:
    """Shifts with J outside [J_MIN, J_MAX] are rejected, in both directions so that the MIS
    technique set stays symmetric (RTXDI rejects outside [1/10, 10] too): such a shift concentrates
    or spreads the sample's density so far that reusing it adds variance rather than removing it."""
    return (J >= J_MIN) & (J <= J_MAX)


def receiver_origins(recv: Receivers) -> np.ndarray:
    """The start of every visibility ray from these receivers: x_v moved off its surface by its error
    bound to the side its camera-facing geometric normal points to (pbrt-v4 OffsetRayOrigin), which
    is the side of every sample the target accepts (reconnection requires wi . n_g > 0)."""
    return g.offset_ray_origin(recv.xv, recv.xv_err, recv.ng, recv.ng)


def sample_origins(xs: np.ndarray, ns: np.ndarray) -> np.ndarray:
    """The far end of every visibility ray to these samples: x_s moved off its surface to the side of
    its oriented normal n_s (the side L_o leaves from, where every receiver that can see it lies).
    x_s is re-evaluated from barycentrics (float32): its error bound is gamma(7) max |x_s,i|."""
    xs32, ns32 = np.asarray(xs, np.float32), np.asarray(ns, np.float32)
    return g.offset_ray_origin(xs32, g.gamma(7) * g.row_max(np.abs(xs32)), ns32, ns32)


def clear_between(tracer, o: np.ndarray, q: np.ndarray, ok: np.ndarray | None = None) -> np.ndarray:
    """(N,) bool: nothing lies between the offset points o and q (pbrt-v4 SpawnRayTo: the ray stops
    short of q by the shadow epsilon); False where o = q or ok is False.  float32 throughout:
    the difference of two float32 points is correctly rounded."""
    one = np.float32(1)
    seg = q - o
    L = np.sqrt(g.dot(seg, seg))
    ok = (L > 0) if ok is None else ok & (L > 0)
    dirs = g.scale(seg, one / np.where(L > 0, L, one))
    tmax = L * (one - SHADOW_EPSILON)
    if ok.all():
        return ~tracer.occluded(o, dirs, tmax)
    out = np.zeros(len(o), bool)
    cast = np.flatnonzero(ok)
    out[cast] = ~tracer.occluded(np.take(o, cast, axis=0), np.take(dirs, cast, axis=0), tmax[cast])
    return out


def transmittance_to(ctx, recv: Receivers, xs: np.ndarray, ns: np.ndarray) -> np.ndarray:
    """(N, 3) fraction of the light from samples x_s that reaches receivers x_v through transparent
    surfaces (transparency.transmittance over the segment visible() tests)."""
    d = np.asarray(xs, np.float32) - recv.xv
    o = g.offset_ray_origin(recv.xv, recv.xv_err, recv.ng, d)
    q = sample_origins(xs, ns)
    one = np.float32(1)
    seg = q - o
    L = np.sqrt(g.dot(seg, seg))
    dirs = g.scale(seg, one / np.where(L > 0, L, one))
    return transmittance(ctx, o, dirs, L * (one - SHADOW_EPSILON))


def visible(tracer, recv: Receivers, xs: np.ndarray, ns: np.ndarray, rows=None) -> np.ndarray:
    """Is x_s visible from x_v?  Both ends are offset by their error bounds (pbrt-v4 SpawnRayTo).
    rows: the receivers (of recv) the samples xs belong to; None = all, in order.  The resampling
    passes, which test only samples their target accepts, use receiver_origins / sample_origins
    computed once per pass and clear_between instead."""
    if len(xs) == 0:
        return np.zeros(0, bool)
    if rows is None:
        xv, xv_err, ng = recv.xv, recv.xv_err, recv.ng
    else:   # only what the ray needs, not the whole receiver
        xv, xv_err, ng = np.take(recv.xv, rows, axis=0), recv.xv_err[rows], np.take(recv.ng, rows, axis=0)
    d = np.asarray(xs, np.float32) - xv
    # A receiver behind the sample's side cannot see it (x_s is only offset towards its own side).
    front = g.dot(d, np.asarray(ns, np.float32)) < 0
    return clear_between(tracer, g.offset_ray_origin(xv, xv_err, ng, d), sample_origins(xs, ns), front)


def splits_specular_bounces(ctx, paths: int) -> bool:
    """Whether light through a specular first bounce is path traced by all `paths` direct-light
    paths (initial_candidates): only with several paths, bounces, and a material that can be
    anything but Lambertian."""
    return (paths > 1 and ctx.settings.max_bounces > 0 and ctx.plan.glossy
            and any(c.kind != "diffuse" for cs in ctx.mt.closures for c in cs))


def specular_x_s(ctx, surf) -> np.ndarray:
    """(N,) bool: first-bounce points x_s ReSTIR GI cannot reconnect to (not rough_enough: glass,
    mirrors, smooth gloss), from the material at the point alone (lobes seen along the normal), so
    every path of a pixel and every frame draw the same line.  Lambertian materials are skipped."""
    out = np.zeros(len(surf.tri), bool)
    lambertian = np.array([all(c.kind == "diffuse" for c in cs) for cs in ctx.mt.closures], bool)
    rows = np.flatnonzero(~lambertian[surf.material]) if len(lambertian) else np.zeros(0, np.int64)
    if len(rows):
        out[rows] = ~rough_enough(shading.lobes(ctx, surf.take(rows)))
    return out
