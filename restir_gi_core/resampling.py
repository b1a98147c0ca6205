"""The mathematics of resampled importance sampling (RIS) and its MIS weights, on columns of
per-pixel values: selection, contribution weights, pairwise MIS with confidences, and ``combine``,
which resamples a pixel's canonical candidate together with the candidates shifted to it.

References: Talbot et al. 2005 (RIS); Bitterli et al. 2020, Alg. 1 and Eq. 6-7 (streaming RIS,
W = w_sum / (M p_hat)); Lin et al. 2022, "Generalized Resampled Importance Sampling" (GRIS), and
Wyman et al. 2023, "A Gentle Introduction to ReSTIR", §5 (pairwise MIS with confidence weights).
Everything is float64, and every weight that is not finite and positive counts as 0.
"""
from __future__ import annotations

import numpy as np


def columns(a) -> list:
    """An (N, k) array or a list of k (N,) arrays as a list of (N,) columns.  The resampling
    primitives work column by column: numpy reductions over a short last axis, and arithmetic on
    its strided columns, cost several times what contiguous (N,) arrays do."""
    return [a[:, j] for j in range(a.shape[1])] if isinstance(a, np.ndarray) else list(a)


def pick(cols: list, idx: np.ndarray) -> np.ndarray:
    """cols[idx[r]][r] for every row r (a gather across a list of (N,) columns)."""
    out = np.array(cols[0], copy=True)
    for j in range(1, len(cols)):
        np.copyto(out, cols[j], where=idx == j)
    return out


def select_clean(w: list, u: np.ndarray):
    """Pick one of k columns per row with probability w / sum(w), by one draw u on the running sum
    (the same distribution as streaming the candidates through Alg. 1's Update one by one).

    w: k (N,) weight columns, already finite and >= 0; u: (N,) uniforms.  Returns (index (N,),
    w_sum (N,)); rows with w_sum = 0 return index k - 1 and must be treated as empty."""
    k = len(w)
    running, total = [], None
    for c in w:
        total = c.copy() if total is None else total + c
        running.append(total)
    target = u * total
    idx = np.zeros(len(u), np.int64)
    for c in running:
        idx += c <= target
    idx = np.minimum(idx, k - 1)
    # Never land on a zero-weight column because of rounding at the top of the range.
    bad = pick(w, idx) <= 0
    if bad.any():
        last_pos = np.zeros(len(u), np.int64)
        for j in range(1, k):
            np.copyto(last_pos, j, where=w[j] > 0)
        idx = np.where(bad, last_pos, idx)
    return idx, total


def contribution_weight(wsum: np.ndarray, p_hat_selected: np.ndarray, normaliser=None) -> np.ndarray:
    """W = w_sum / (normaliser * p_hat(y)) (Eq. 7 with normaliser = M; MIS-weighted w_sum: 1)."""
    den = p_hat_selected if normaliser is None else normaliser * p_hat_selected
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        W = np.where(den > 0, wsum / np.where(den > 0, den, 1), 0.0)
    return np.where(np.isfinite(W) & (W > 0), W, 0.0)


def pairwise_weights(c_c, c_i: list, canonical=None, neighbour=None):
    """Pairwise MIS weights with confidences (GRIS / "A Gentle Introduction to ReSTIR" §5), column
    by column (see columns).

    The canonical technique c (confidence c_c) is split into k equal shares, one paired with each
    neighbour technique i (confidence c_i); pair i carries the share s_i = (c_i + c_c/k) / C of the
    total C = c_c + sum c_i and splits it by a balance heuristic of c_i p_i and (c_c/k) p_c.  At any
    point x the weights of all techniques sum to 1 wherever p_c(x) > 0 (tests/test_resampling.py).

    c_c: (N,); c_i: k columns.  canonical = (p_c(y_c) (N,), [p_i(y_c)]) gives m_c at the canonical
    sample y_c; neighbour = ([p_c(y_i)], [p_i(y_i)]) gives m_i at each neighbour's own sample y_i;
    every p in the measure of the canonical domain.  Returns (m_c or None, [m_i] or None).
    """
    k = len(c_i)
    n = len(c_c)
    if k == 0:
        return (np.ones(n) if canonical is not None else None), ([] if neighbour is not None else None)
    C = c_c + sum(c_i)
    C_safe = np.where(C > 0, C, 1)
    cc_k = c_c / k
    m_c = np.zeros(n) if canonical is not None else None
    m_i = [] if neighbour is not None else None

    def part(num, den, share):
        out = np.zeros(n)
        with np.errstate(divide="ignore", invalid="ignore"):
            np.divide(share * num, den, out=out, where=den > 0)
        return out
    for j in range(k):
        share = (c_i[j] + cc_k) / C_safe
        if canonical is not None:
            b = cc_k * canonical[0]
            m_c += part(b, c_i[j] * canonical[1][j] + b, share)
        if neighbour is not None:
            a = c_i[j] * neighbour[1][j]
            m_i.append(part(a, a + cc_k * neighbour[0][j], share))
    if m_c is not None:
        m_c = np.where(C > 0, m_c, 1.0)
    return m_c, m_i


def combine(c_c, p_c, W_c, c_i, p_q_yi, W_i, J_i, p_i_own, p_i_yc, u, unbiased: bool):
    """Resample the canonical candidate and k shifted candidates.

    All arrays are per pixel; the *_i ones are (N, k) arrays or lists of k (N,) columns.  p_q_yi:
    target at q of candidate i shifted to q; p_i_own: candidate i's target in its own domain; p_i_yc:
    domain i's target of the canonical sample shifted there, times that shift's Jacobian.  Returns
    (choice (N,) with -1 = canonical, W (N,), M (N,), the chosen candidate's target at q (N,), the
    k + 1 resampling weights as (N,) columns, the canonical first).
    """
    c_i, p_q_yi, W_i, J_i, p_i_own, p_i_yc = (columns(a) for a in (c_i, p_q_yi, W_i, J_i, p_i_own, p_i_yc))
    k = len(c_i)
    if unbiased:
        p_i_in_c = []
        for j in range(k):
            q = np.zeros(len(u))
            with np.errstate(divide="ignore", invalid="ignore"):
                np.divide(p_i_own[j], J_i[j], out=q, where=J_i[j] > 0)
            p_i_in_c.append(q)
        m_c, m_i = pairwise_weights(c_c, c_i, canonical=(p_c, p_i_yc), neighbour=(p_q_yi, p_i_in_c))
        w = [m_c * p_c * W_c] + [m_i[j] * p_q_yi[j] * W_i[j] * J_i[j] for j in range(k)]
    else:
        w = [c_c * p_c * W_c] + [c_i[j] * p_q_yi[j] * W_i[j] * J_i[j] for j in range(k)]
    w = [np.where(np.isfinite(x) & (x > 0), x, 0.0) for x in w]
    idx, wsum = select_clean(w, u)
    p_sel = pick([p_c] + p_q_yi, idx)
    M = c_c + sum(c_i)
    W = contribution_weight(wsum, p_sel, None if unbiased else M)
    return idx - 1, W, M, p_sel, w
