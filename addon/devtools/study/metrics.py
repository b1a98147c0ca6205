"""How far a method's images are from the reference, and what that costs per second."""
from __future__ import annotations

import math

import flip_evaluator as flip
import numpy as np
from scipy import stats

from ..images import rel_mse


def rel_mse_per_pixel(img, ref) -> float:
    """mean((img - ref)^2 / (ref^2 + 0.01)): relMSE per pixel, so dark regions count too."""
    img, ref = np.asarray(img, np.float64)[..., :3], np.asarray(ref, np.float64)[..., :3]
    return float(np.mean((img - ref) ** 2 / (ref ** 2 + 0.01)))


def flip_mean(img, ref):
    """(mean HDR-FLIP error, FLIP error map) of img against ref."""
    err, mean, _ = flip.evaluate(np.ascontiguousarray(ref[..., :3], np.float32),
                                 np.ascontiguousarray(img[..., :3], np.float32), "HDR")
    return float(mean), err


def method_row(scene: str, label: str, budget: str, runs: list, ref: np.ndarray, export_seconds: float,
               chains: int = 0) -> dict:
    """One row of the study's tables: a method at one budget over its seeds.  runs: (image, seconds,
    extra) per seed, the seconds including extra["denoise_seconds"] where OIDN ran.  chains: ReSTIR
    reservoir chains per pixel (0: not ReSTIR)."""
    imgs = np.stack([r[0] for r in runs])
    secs = np.array([r[1] for r in runs])
    bvh = [r[2].get("stages", {}).get("bvh_build", 0.0) + r[2].get("stages", {}).get("flatten", 0.0) for r in runs]
    e = np.array([rel_mse(i, ref) for i in imgs])
    k = len(e)
    denom = np.mean(ref ** 2)
    var = float(np.mean(imgs.var(axis=0, ddof=1)) / denom) if k > 1 else float("nan")
    # E[(mean - ref)^2] = bias^2 + variance / K: subtract the seed-mean's own variance.
    bias2 = float(max(0.0, np.mean((imgs.mean(axis=0) - ref) ** 2) / denom - (var / k if k > 1 else 0.0)))
    ci = float(stats.t.ppf(0.975, k - 1) * e.std(ddof=1) / math.sqrt(k)) if k > 1 else 0.0
    return {"scene": scene, "method": label, "budget": budget, "seconds": float(np.median(secs)),
            "relmse": float(np.mean(e)), "relmse_ci95": ci,
            "relmse_per_pixel": float(np.mean([rel_mse_per_pixel(i, ref) for i in imgs])),
            "flip": float(np.mean([flip_mean(i, ref)[0] for i in imgs])), "bias2": bias2, "variance": var,
            "efficiency": float(1 / (np.mean(e) * np.median(secs))), "seeds": k,
            "bvh_seconds": float(np.median(bvh)), "export_seconds": export_seconds, "chains": chains,
            "denoise_seconds": float(np.median([r[2].get("denoise_seconds", 0.0) for r in runs]))}


def equal_error_seconds(pt_rows: list, relmse: float) -> float:
    """The path tracer's time for a given relMSE, from a log-log line fitted to its budgets (nan if
    its error does not fall with time)."""
    lt = np.log([r["seconds"] for r in pt_rows])
    le = np.log([r["relmse"] for r in pt_rows])
    slope, icpt = np.polyfit(lt, le, 1)
    return float(np.exp((math.log(relmse) - icpt) / slope)) if slope < 0 else float("nan")
