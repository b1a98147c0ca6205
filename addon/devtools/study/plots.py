"""The study's figures: error versus time, error per frame, time per stage, crops with FLIP maps."""
from __future__ import annotations

import os

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402  (after choosing the file-only backend)

from ..images import rel_mse  # noqa: E402
from .methods import scene_order  # noqa: E402
from .metrics import flip_mean  # noqa: E402


def _label_error_axes(ax, title, xlabel, legend_size):
    """Log relMSE axis, labels, title and legend of one scene's error plot."""
    ax.set_yscale("log")
    ax.set_xlabel(xlabel)
    ax.set_ylabel("relMSE")
    ax.set_title(title)
    ax.legend(fontsize=legend_size)


def error_vs_time(out, rows):
    """Log-log: path tracing as a line over its budgets with a 95 % band, every other method as a
    point with its interval, and a slope -1 guide (an unbiased estimator's MSE x time is constant)."""
    scenes = scene_order(rows)
    fig, axs = plt.subplots(1, len(scenes), figsize=(6 * len(scenes), 4.5), squeeze=False)
    for ax, sc in zip(axs[0], scenes):
        rs = [r for r in rows if r["scene"] == sc]
        pt = sorted([r for r in rs if r["method"] == "Path tracing"], key=lambda r: r["seconds"])
        t = np.array([r["seconds"] for r in pt])
        e = np.array([r["relmse"] for r in pt])
        ci = np.array([r["relmse_ci95"] for r in pt])
        ax.plot(t, e, "o-", label="Path tracing")
        ax.fill_between(t, np.maximum(e - ci, e * 0.05), e + ci, alpha=0.2)
        if len(t):
            ax.plot(t, e[0] * t[0] / t, "k--", lw=0.8, label="slope -1")
        for r in rs:
            if r["method"] == "Path tracing":
                continue
            ax.errorbar([r["seconds"]], [r["relmse"]], yerr=[[min(r["relmse_ci95"], r["relmse"] * 0.95)], [r["relmse_ci95"]]],
                        fmt=("*" if "OIDN" in r["method"] else "s" if "Cycles" in r["method"] else "^"),
                        label=r["method"], capsize=3)
        ax.set_xscale("log")
        _label_error_axes(ax, sc, "render seconds (export and BVH excluded)", 6)
    fig.tight_layout()
    fig.savefig(os.path.join(out, "error_vs_time.png"), dpi=90)
    plt.close(fig)


def error_per_frame(out, rows, frame_rows):
    """How fast history pays off: ReSTIR GI's error on each frame against equal-time path tracing."""
    scenes = scene_order(rows)
    fig, axs = plt.subplots(1, len(scenes), figsize=(6 * len(scenes), 3.5), squeeze=False)
    for ax, sc in zip(axs[0], scenes):
        for method in ("ReSTIR GI", "Path tracing (equal time)"):
            rs = [r for r in frame_rows if r["scene"] == sc and r["method"] == method]
            fr = sorted({r["frame"] for r in rs})
            ax.plot(fr, [np.mean([r["relmse"] for r in rs if r["frame"] == f]) for f in fr], "o-", label=method)
        _label_error_axes(ax, sc, "frame", 7)
    fig.tight_layout()
    fig.savefig(os.path.join(out, "error_per_frame.png"), dpi=90)
    plt.close(fig)


def stage_times(out, stages: dict):
    """Seconds per stage of one frame, per method ({method: {stage: seconds}})."""
    fig, ax = plt.subplots(figsize=(8, 4))
    keys = sorted({k for v in stages.values() for k in v})
    names = list(stages)
    bottom = np.zeros(len(names))
    for k in keys:
        vals = np.array([stages[n].get(k, 0.0) for n in names])
        ax.barh(names, vals, left=bottom, label=k)
        bottom += vals
    ax.set_xlabel("seconds per frame")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(os.path.join(out, "stage_times.png"), dpi=90)
    plt.close(fig)


def crops(out, name, ref, results, frame):
    """The reference beside path tracing, ReSTIR GI (with and without ReSTIR DI) and Cycles at equal
    time, and both denoised, with FLIP maps (the methods the run has)."""
    pick = [("Path tracing", "4 spp"), ("ReSTIR GI", f"frame {frame}"), ("ReSTIR DI + GI", f"frame {frame}"),
            ("Cycles (equal time)", None), ("ReSTIR GI + OIDN", f"frame {frame}"), ("Cycles + OIDN (equal time)", None)]
    pick = [(label, budget) for label, budget in pick
            if any(k[0] == label and (budget is None or k[1] == budget) for k in results)]
    tm = lambda x: np.clip(x, 0, 1) ** (1 / 2.2)  # noqa: E731  (display only)
    fig, ax = plt.subplots(2, 1 + len(pick), figsize=(4 * (1 + len(pick)), 5.5), squeeze=False)
    ax[0, 0].imshow(tm(ref))
    ax[0, 0].set_title("reference")
    ax[1, 0].axis("off")
    col = 1
    for label, budget in pick:
        key = next(k for k in results if k[0] == label and (budget is None or k[1] == budget))
        img = results[key][0][0]
        _, err = flip_mean(img, ref)
        ax[0, col].imshow(tm(img))
        ax[0, col].set_title(f"{label} ({key[1]})\nrelMSE {rel_mse(img, ref):.4f}", fontsize=9)
        ax[1, col].imshow(err)
        ax[1, col].set_title("FLIP error", fontsize=9)
        col += 1
    for a_ in ax.ravel():
        a_.set_xticks([])
        a_.set_yticks([])
    fig.tight_layout()
    fig.savefig(os.path.join(out, f"crops_{name}.png"), dpi=80)
    plt.close(fig)
