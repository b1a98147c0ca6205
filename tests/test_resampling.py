"""RIS and its MIS weights (restir_gi_core/resampling.py): resampling is unbiased for any M, fails
without support, selection and merging have the right distribution, pairwise MIS weights are a
partition of unity, and empty candidates change nothing."""
import numpy as np
from scipy import stats

from restir_gi_core.resampling import columns, combine, contribution_weight, pairwise_weights, select_clean

TRIALS = 200_000
rng = np.random.default_rng(0)


def select_categorical(weights, u):
    """select_clean of raw (N, K) weights: non-finite and negative weights count as 0."""
    return select_clean([np.where(np.isfinite(c) & (c > 0), c, 0.0) for c in columns(weights)], u)


def select_streaming(weights, u):
    """The same choice made by streaming the candidates through Alg. 1's Update, one uniform each."""
    n, k = weights.shape
    wsum = np.zeros(n)
    idx = np.zeros(n, np.int64)
    for j in range(k):
        w = np.where(np.isfinite(weights[:, j]) & (weights[:, j] > 0), weights[:, j], 0.0)
        wsum += w
        with np.errstate(invalid="ignore", divide="ignore"):
            take = u[:, j] * wsum < w
        idx = np.where(take, j, idx)
    return idx, wsum


def ris_estimate(M, target, seed=0):
    """E[f(y) W] for f(x) = x^2 on [0, 1] (integral 1/3), uniform source pdf, target p_hat != f."""
    r = np.random.default_rng(seed)
    x = r.random((TRIALS, M))
    w = target(x) / 1.0                                  # w = p_hat / p_source
    idx, wsum = select_categorical(w, r.random(TRIALS))
    y = x[np.arange(TRIALS), idx]
    W = contribution_weight(wsum, target(y[:, None])[:, 0], M)
    est = y * y * W
    return est.mean(), est.std() / np.sqrt(TRIALS)


def test_ris_is_unbiased_for_several_M():
    for M in (1, 4, 32):
        mean, se = ris_estimate(M, lambda x: 0.2 + x, seed=M)
        assert abs(mean - 1 / 3) < 4 * se, (M, mean, se)


def test_ris_with_missing_support_is_biased():
    """Negative control: p_hat = 0 on [0, 0.5) loses the integral there (7/24 instead of 1/3)."""
    mean, se = ris_estimate(8, lambda x: np.where(x >= 0.5, x, 0.0), seed=9)
    assert abs(mean - 7 / 24) < 4 * se and abs(mean - 1 / 3) > 10 * se


def test_streaming_equals_categorical_selection():
    w = np.array([0.5, 2.0, 0.0, 1.0, 3.5])
    n = 100_000
    r = np.random.default_rng(1)
    a, _ = select_categorical(np.tile(w, (n, 1)), r.random(n))
    b, _ = select_streaming(np.tile(w, (n, 1)), r.random((n, len(w))))
    exp = w / w.sum() * n
    for idx in (a, b):
        counts = np.bincount(idx, minlength=len(w))
        assert counts[2] == 0
        assert stats.chisquare(counts[w > 0], exp[w > 0]).pvalue > 0.001
    table = np.stack([np.bincount(a, minlength=5)[w > 0], np.bincount(b, minlength=5)[w > 0]])
    assert stats.chi2_contingency(table).pvalue > 0.001


def test_merge_equals_streaming_all_candidates():
    """Merging reservoir A (candidates 0-2) and B (3-5) with weight p_hat(y) W M = w_sum picks each
    candidate with probability w_j / sum(w), as streaming all six would."""
    w = np.array([1.0, 0.5, 2.0, 0.25, 3.0, 1.25])
    n = 120_000
    r = np.random.default_rng(2)
    ia, sa = select_categorical(np.tile(w[:3], (n, 1)), r.random(n))
    ib, sb = select_categorical(np.tile(w[3:], (n, 1)), r.random(n))
    p_hat = w                          # take p_hat = w (uniform source): W = w_sum / (M p_hat(y))
    Wa = contribution_weight(sa, p_hat[ia], 3)
    Wb = contribution_weight(sb, p_hat[3 + ib], 3)
    merged = np.stack([p_hat[ia] * Wa * 3, p_hat[3 + ib] * Wb * 3], axis=1)
    pick, _ = select_categorical(merged, r.random(n))
    final = np.where(pick == 0, ia, 3 + ib)
    counts = np.bincount(final, minlength=6)
    assert stats.chisquare(counts, w / w.sum() * n).pvalue > 0.001


def test_single_candidate_has_w_equal_one_over_pdf():
    pdf = np.array([0.25, 2.0, 7.5])
    p_hat = np.array([3.0, 0.1, 5.0])
    _, wsum = select_categorical((p_hat / pdf)[:, None], np.full(3, 0.3))
    assert np.allclose(contribution_weight(wsum, p_hat, 1), 1 / pdf)


def test_empty_candidates_change_nothing():
    n = 5
    r = np.random.default_rng(3)
    p_c, W_c = r.random(n) + 0.1, r.random(n) + 0.1
    u = r.random(n)
    base = combine(np.ones(n), p_c, W_c, np.zeros((n, 0)), np.zeros((n, 0)), np.zeros((n, 0)), np.zeros((n, 0)),
                   np.zeros((n, 0)), np.zeros((n, 0)), u, True)
    z = np.zeros((n, 2))
    with_empty = combine(np.ones(n), p_c, W_c, z, z, z, z, z, z, u, True)
    assert np.allclose(base[1], with_empty[1]) and np.all(with_empty[0] == -1)
    assert np.allclose(base[1], W_c)


def test_pairwise_mis_is_a_partition_of_unity():
    n, k = 2000, 5
    c_c = rng.uniform(0.5, 20, n)
    c_i = rng.uniform(0, 20, (n, k)) * (rng.random((n, k)) > 0.2)   # some empty neighbours
    pc = rng.uniform(0.01, 3, n)
    pi = rng.uniform(0, 3, (n, k)) * (rng.random((n, k)) > 0.3)     # rejected shifts: p = 0
    # Every technique's weight at the same point x: the canonical one at x (pc, pi), and each
    # neighbour's at x taken as its own sample (p_c(x) = pc, p_i(x) = pi).
    m_c = pairwise_weights(c_c, columns(c_i), canonical=(pc, columns(pi)))[0]
    m_i = np.stack(pairwise_weights(c_c, columns(c_i), neighbour=([pc] * k, columns(pi)))[1], axis=1)
    assert np.allclose(m_c + m_i.sum(axis=1), 1.0)
    assert np.all(m_i[pi == 0] == 0) and np.all((m_c >= 0) & (m_c <= 1 + 1e-12))
