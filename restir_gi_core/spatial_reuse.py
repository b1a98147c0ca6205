"""Spatial reuse (Ouyang et al. 2021, Alg. 4): k neighbours in an adaptive radius (start at a
fraction of the image, halve when nothing is reused, at least 3 px) that pass gbuffer.similar, the
reconnection Jacobian on each shift (rejected outside [1/10, 10] in both directions), and pairwise
MIS with visibility in unbiased mode, 1/M without visibility rays in biased mode.

Unbiased mode casts k + 1 visibility rays per pixel, not 2k.  The k rays from each neighbour's x_v
to the canonical sample are part of the MIS weights: a neighbour's technique can only produce
samples its own x_v sees.  The neighbours' samples shifted to this pixel are resampled with a target
without visibility, and one ray tests the chosen one (W = 0 when it is hidden).  That is unbiased:
at every sample this pixel sees, the weights are the ones a visibility-tested target gives (so
they still sum to 1 there); a hidden sample has zero integrand, so its weight is irrelevant; and a
stored target then includes visibility, as the next pass's MIS weights need.  It only costs
variance where neighbours' samples are often hidden from this pixel (a chosen hidden sample
leaves the pixel without indirect light).  The chosen sample's ray doubles as the final
visibility ray (shading casts none in unbiased mode).

The last pass is shaded with every candidate (shade_all): its selection picks candidate j with
probability w_j / sum(w) and then shades f_j V_j sum(w) / p_hat_j, so the expectation of that over
the selection, sum_j w_j f_j V_j / p_hat_j, has the same mean with none of the selection's noise
(Rao-Blackwell).  f_j = f cos L_o of candidate j at this pixel; it costs a visibility ray to each
neighbour's candidate (k - 1 rays per pixel more than a pass that only selects: the chosen one's
ray serves both).  A pixel's
light then comes from up to k + 1 samples of different colour and size instead of one, which is
most of the noise of reuse where the light arriving comes in several colours (a Cornell box's
walls).  The pass still selects: its reservoirs give the passes (M, reused) and the stats."""
from __future__ import annotations

import numpy as np

from . import rng as rng_mod
from .gbuffer import similar
from .parallel import concat, rows_of
from .reservoir import Reservoirs
from .resampling import combine, pick
from .shift import (clear_between, jacobian_from_terms, jacobian_ok, receiver_origins, reconnection,
                    sample_origins, transmittance_to, visible)

MIN_RADIUS = 3.0
SPATIAL_M_CAP = 500.0  # the paper's spatial cap
# The spatial passes split frames from this size between the threads, below parallel's
# MIN_SPLIT_PIXELS: their work is mostly long array operations and ray queries, which run beside
# each other.  One-off A/B at 160x90 on two threads (frame 8, 6 interleaved rounds, the same image):
# the passes took 0.090 -> 0.076 s on the sun room, 0.091 -> 0.075 s on many lights, 0.108 ->
# 0.099 s on the animation, 0.076 -> 0.070 s on the Cornell box, 0.304 -> 0.293 s on features.
# The temporal pass split the same way was slower (the animation 0.071 -> 0.105 s).
SPLIT_MIN_PIXELS = 4096


def spatial_reuse(ctx, gbuf, res: Reservoirs, radius: np.ndarray, keys, pass_index: int, stats,
                  shade_all: bool = False):
    """One spatial pass over the frame, in pixel chunks on all threads (parallel.py).  Every chunk
    reads the whole input frame; radius is updated in place (each chunk writes its own rows).
    Returns the reservoirs, and with shade_all the pass's indirect light of every pixel, (N, 3)
    float64 f cos L_o W over all its candidates (module doc), which replaces restir_gi.shade."""
    n = len(res)
    # Each pixel's target of its own sample and its Jacobian term (the denominator of every shift of
    # that sample away from it), as the stage that gave the pixel its sample computed them.
    term_own = res.jterm
    p_own = np.empty(n)
    # Both ends of every visibility ray, once per pass: a shift is tested only where its target
    # accepted the sample, so the ray leaves x_v on its normal's side and reaches x_s on its own.
    unbiased = ctx.settings.restir_unbiased
    ends = (np.empty((n, 3), np.float32), np.empty((n, 3), np.float32)) if unbiased else None

    def per_pixel(a, b):     # every chunk fills its own rows
        p_own[a:b] = res.p_hat[a:b] * (res.has_sample[a:b] & gbuf.valid[a:b])
        if unbiased:
            ends[0][a:b] = receiver_origins(rows_of(gbuf.recv, a, b))
            ends[1][a:b] = sample_origins(res.xs[a:b], res.ns[a:b])
    ctx.runner.map(per_pixel, n)
    parts = ctx.runner.map(lambda a, b: spatial_pass(ctx, gbuf, res, p_own, term_own, radius, keys,
                                                     pass_index, a, b, ends, shade_all), n, min_split=SPLIT_MIN_PIXELS)
    stats.reused_spatial += sum(part[1] for part in parts)
    out = concat([part[0] for part in parts], ctx.runner)
    if not shade_all:
        return out
    return out, np.concatenate([part[2] for part in parts])


def spatial_pass(ctx, gbuf, res: Reservoirs, p_own: np.ndarray, term_own: np.ndarray,
                 radius: np.ndarray, keys, pass_index: int, a: int, b: int, ends=None, shade_all: bool = False):
    """The reservoirs of pixels a..b-1 after one spatial pass, and how many took a neighbour's sample
    (and with shade_all their indirect light over all candidates, (b - a, 3): module doc).

    p_own, term_own: every pixel's target of its own sample and its Jacobian term (the stored
    Reservoirs.p_hat / jterm), looked up for the neighbours: J of a shift = the destination's term /
    the source's.  ends: every pixel's (receiver_origins, sample_origins), the two ends of its
    visibility rays (unbiased mode)."""
    s = ctx.settings
    k = s.restir_neighbours
    # The spatial result is only shaded (the history keeps the temporal reservoirs): no path records.
    out = res.rows_copy(a, b, paths=False)
    rows = a + np.flatnonzero(gbuf.valid[a:b])
    light = np.zeros((b - a, 3)) if shade_all else None
    if k == 0 or len(rows) == 0:
        return (out, 0, light) if shade_all else (out, 0)
    W_, H_ = s.width, s.height
    n = len(rows)
    px, py = rows % W_, rows // W_
    keys_r, radius_r = keys[rows], np.take(radius, rows).astype(np.float32)
    # Per neighbour slot j: 1-D arrays over the rows (reservoir.columns), as combine takes them.
    # Offsets in float32 (exact for pixel coordinates; numpy's float32 sin/cos are vectorised).
    px32, py32 = px.astype(np.float32), py.astype(np.float32)
    nb = []
    for j in range(k):
        u = rng_mod.uniform(keys_r, "restir_neighbours", pass_index * 64 + j, 2)
        r = radius_r * np.sqrt(u[:, 0])
        ang = np.float32(2 * np.pi) * u[:, 1]
        qx = np.minimum(np.maximum(np.rint(px32 + r * np.cos(ang)), 0), W_ - 1).astype(np.int64)
        qy = np.minimum(np.maximum(np.rint(py32 + r * np.sin(ang)), 0), H_ - 1).astype(np.int64)
        q = qy * W_ + qx
        nb.append(np.where(q != rows, q, -1))
    # Geometric similarity (depends on the G-buffer only, so it picks the MIS technique set).
    ng_q = np.take(gbuf.recv.ng, rows, axis=0)
    mat_q = np.take(gbuf.recv.material, rows)
    dq = np.take(gbuf.depth, rows)
    sim = []
    for j in range(k):
        nbc = np.maximum(nb[j], 0)
        dn = np.take(gbuf.depth, nbc)
        sim.append((nb[j] >= 0) & np.take(gbuf.valid, nbc)
                   & similar(np.take(gbuf.recv.ng, nbc, axis=0), dn, np.take(gbuf.recv.material, nbc), ng_q, dq, mat_q))
    radiance_only = s.restir_target == "radiance"
    glossy = ctx.plan.glossy
    recv_q = gbuf.recv.take(rows, lean=not glossy)
    # Only the fields the shifts read are gathered (whole reservoirs would be 14 arrays each time).
    C_xs, C_ns, C_Lo = (np.take(f, rows, axis=0) for f in (res.xs, res.ns, res.Lo))
    C_has = (np.take(res.s_inst, rows) >= 0) & (np.take(res.W, rows) > 0)
    C_shiftable = C_has & np.take(res.s_rough, rows)
    # A neighbour's target of its own sample is its canonical target: look it up by pixel.
    p_c = np.take(p_own, rows)
    term_q = np.take(term_own, rows)
    cols = {name: [np.zeros(n) for _ in range(k)] for name in ("c_i", "p_q_yi", "W_i", "J_i", "p_i_own", "p_i_yc",
                                                               "term")}
    fcos_i = [None] * k       # shade_all: f cos of candidate j at q, (len(live_j), 3), and its rows
    live_i = [np.zeros(0, np.int64)] * k
    samples_i = [None] * k    # shade_all: candidate j's (x_s, n_s, L_o) at those rows
    for j in range(k):
        live = np.flatnonzero(sim[j])
        if len(live) == 0:
            continue
        src = nb[j][live]
        n_xs, n_ns, n_Lo = (np.take(f, src, axis=0) for f in (res.xs, res.ns, res.Lo))
        rq = recv_q.take(live, lean=not glossy)
        W_src = np.take(res.W, src)
        cols["c_i"][j][live] = np.take(res.M, src)
        # Neighbour's sample shifted to q.
        p, fc, term = reconnection(rq, n_xs, n_Lo, glossy, radiance_only, n_ns, want_fcos=shade_all)
        if shade_all:
            fcos_i[j], live_i[j], samples_i[j] = fc, live, (n_xs, n_ns, n_Lo)
        J = jacobian_from_terms(term, np.take(term_own, src))
        okj = (np.take(res.s_inst, src) >= 0) & (W_src > 0) & np.take(res.s_rough, src) & jacobian_ok(J)
        p *= okj      # without visibility: the chosen sample's ray follows the selection (module doc)
        cols["p_q_yi"][j][live] = p
        cols["term"][j][live] = term
        cols["W_i"][j][live] = W_src
        cols["J_i"][j][live] = J * okj
        cols["p_i_own"][j][live] = np.take(p_own, src)
        if s.restir_unbiased:
            # Canonical sample shifted to the neighbour, for the canonical MIS weight.
            rn = gbuf.recv.take(src, lean=not glossy)
            c_xs, c_ns = np.take(C_xs, live, axis=0), np.take(C_ns, live, axis=0)
            pc, _, term_c = reconnection(rn, c_xs, np.take(C_Lo, live, axis=0), glossy, radiance_only, c_ns,
                                         want_fcos=False)
            Jc = jacobian_from_terms(term_c, np.take(term_q, live))
            pc *= np.take(C_shiftable, live) & jacobian_ok(Jc)
            v = np.flatnonzero(pc > 0)
            pc[v] *= clear_between(ctx.visibility, np.take(ends[0], src[v], axis=0), np.take(ends[1], rows[live[v]], axis=0))
            cols["p_i_yc"][j][live] = pc * Jc
    u = rng_mod.uniform(keys_r, "restir_select", 16 + pass_index, 1)[:, 0].astype(np.float64)
    choice, W, M, p_sel, w = combine(np.take(res.M, rows), p_c, np.take(res.W, rows), *(
        cols[name] for name in ("c_i", "p_q_yi", "W_i", "J_i", "p_i_own", "p_i_yc")), u, s.restir_unbiased)
    took = np.flatnonzero(choice >= 0)
    src = pick(nb, choice)[took]
    tested = None
    if shade_all:
        light[rows - a], tested = _shade_candidates(ctx, recv_q, rows, C_xs, C_ns, C_Lo, p_c, w, nb, fcos_i,
                                                    live_i, samples_i, cols["p_q_yi"], ends,
                                                    None if s.restir_unbiased else M)
    if s.restir_unbiased and len(took):
        # The chosen neighbour sample's visibility from this pixel (the canonical one was tested);
        # shading over all candidates has traced it already wherever it had weight.
        seen = np.zeros(len(took), bool)
        todo = np.arange(len(took))
        if tested is not None:
            done, vis = tested
            known = done[took, choice[took]]
            seen[known] = vis[took[known], choice[took[known]]]
            todo = np.flatnonzero(~known)
        if len(todo):
            seen[todo] = clear_between(ctx.visibility, np.take(ends[0], rows[took[todo]], axis=0),
                                       np.take(ends[1], src[todo], axis=0))
        W[took] *= seen
        p_sel[took] *= seen
        hidden = int(len(took) - seen.sum())
    else:
        hidden = 0
    o = rows[took] - a
    for name in res.sample_fields(paths=False):
        getattr(out, name)[o] = np.take(getattr(res, name), src, axis=0)
    out.W[rows - a] = W
    out.M[rows - a] = np.minimum(M, SPATIAL_M_CAP)
    out.wsum[rows - a] = W * p_sel
    out.p_hat[rows - a] = p_sel
    out.jterm[rows - a] = pick([term_q] + cols["term"], choice + 1)
    # Adaptive radius: halve where no neighbour could contribute, down to 3 px.
    reused_any = np.logical_or.reduce([x > 0 for x in w[1:]])
    radius[rows] = np.where(reused_any, radius[rows], np.maximum(MIN_RADIUS, radius[rows] * 0.5))
    if shade_all:
        return out, len(took) - hidden, light
    return out, len(took) - hidden


def _shade_candidates(ctx, recv_q, rows, C_xs, C_ns, C_Lo, p_c, w, nb, fcos_i, live_i, samples_i, p_q_yi, ends, M):
    """sum_j w_j f_j V_j / p_hat_j over the canonical sample and the k shifted ones (module doc), at
    the receivers recv_q of pixels `rows`: (len(rows), 3) float64.  samples_i[j]: neighbour j's
    (x_s, n_s, L_o) at the rows live_i[j].  w: combine's resampling weights
    (canonical first); M: None in unbiased mode, else the 1/M normaliser of biased mode (whose
    selection-based shading tests every sample's visibility; unbiased mode's canonical sample was
    tested where it was made or shifted here).  Also returns, with `ends` (unbiased mode), which
    neighbour samples' visibility it traced and what it found ((len(rows), k) bool each), else None."""
    glossy = ctx.plan.glossy
    n = len(rows)
    est = np.zeros((n, 3))
    k = len(fcos_i)
    tested = (np.zeros((n, k), bool), np.zeros((n, k), bool)) if ends is not None else None

    def coefficient(wj, pj, sel):
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            c = np.where(pj > 0, wj / np.where(pj > 0, pj, 1), 0.0)
            if M is not None:
                c = c / np.where(M[sel] > 0, M[sel], 1)
        return np.where(np.isfinite(c), c, 0.0)

    def add(sel, coef, recv, xs, ns, Lo, fc, seen):
        contrib = fc * Lo * (coef * seen)[:, None]
        if ctx.plan.alpha:    # through transparent surfaces on the way (the target saw T > 0)
            contrib *= transmittance_to(ctx, recv, xs, ns)
        est[sel] += contrib

    # The canonical sample.
    c0 = coefficient(w[0], p_c, slice(None))
    sel = np.flatnonzero(c0 > 0)
    if len(sel):
        rq = recv_q.take(sel, lean=not glossy)
        xs, ns, Lo = np.take(C_xs, sel, axis=0), np.take(C_ns, sel, axis=0), np.take(C_Lo, sel, axis=0)
        _p, fc, _t = reconnection(rq, xs, Lo, glossy, False, ns)
        seen = np.ones(len(sel)) if M is None else visible(ctx.visibility, rq, xs, ns)
        add(sel, c0[sel], rq, xs, ns, Lo, fc, seen)
    # Each neighbour's sample shifted here: its visibility from this pixel.
    for j in range(k):
        live = live_i[j]
        if len(live) == 0:
            continue
        cj = coefficient(w[j + 1][live], p_q_yi[j][live], live)
        keep = np.flatnonzero(cj > 0)
        if len(keep) == 0:
            continue
        sel = live[keep]
        src = nb[j][sel]
        xs, ns, Lo = (np.take(f, keep, axis=0) for f in samples_i[j])
        # The receivers only for transmittance and biased mode's visibility (unbiased mode's rays
        # run between the precomputed ends).
        rq = recv_q.take(sel, lean=not glossy) if ends is None or ctx.plan.alpha else None
        if ends is not None:
            seen = clear_between(ctx.visibility, np.take(ends[0], rows[sel], axis=0), np.take(ends[1], src, axis=0))
            tested[0][sel, j], tested[1][sel, j] = True, seen
        else:
            seen = visible(ctx.visibility, rq, xs, ns)
        add(sel, cj[keep], rq, xs, ns, Lo, fcos_i[j][keep], seen.astype(np.float64))
    return np.where(np.isfinite(est), est, 0.0), tested
