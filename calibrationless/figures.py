"""The report's figures: the paper's Fig. 4 (hidden-unit sweep), 5 (per sample) and 7 (planes), and
reliability curves, drawn with matplotlib's Agg backend (imported only when a figure is drawn)."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from calibrationless.features import AXES


def have_matplotlib() -> bool:
    import importlib.util

    return importlib.util.find_spec("matplotlib") is not None


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def slug(text: str) -> str:
    return re.sub(r"[^a-z0-9]+", "-", text.lower()).strip("-")


def plot_hidden_sweep(sweep: dict, path: Path) -> Path:
    """Fig. 4: test MAE on one axis against the number of hidden units, mean with min/max bars."""
    plt = _pyplot()
    sizes = np.asarray(sweep["sizes"])
    mean = np.asarray(sweep["mean_mm"])
    lo, hi = np.asarray(sweep["min_mm"]), np.asarray(sweep["max_mm"])
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.errorbar(sizes, mean, yerr=[mean - lo, hi - mean], fmt="o-", capsize=3, color="tab:blue", ms=4)
    ax.set_xlabel("hidden units")
    ax.set_ylabel(f"MAE, axis {sweep.get('axis', '?').upper()} (mm)")
    ax.set_title(
        f"Hidden-layer size ({sweep.get('runs', '?')} runs each, {sweep.get('epochs', '?')} epochs, "
        f"{sweep.get('split', '?')} split)"
    )
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def location_order(truth_m: np.ndarray) -> np.ndarray:
    """Samples sorted by location (x, then y, then z), so samples of one reference point sit together."""
    t = np.round(np.asarray(truth_m) * 1e6)
    return np.lexsort((t[:, 2], t[:, 1], t[:, 0]))


def plot_reliability(curves: dict[str, dict], path: Path) -> Path:
    """Observed against nominal coverage of the Gaussian intervals, per axis and curve (label -> the
    ``reliability`` dict of ``evaluate_model``); the diagonal is a calibrated sigma."""
    plt = _pyplot()
    fig, axes = plt.subplots(1, 3, figsize=(11, 3.8), sharey=True)
    for i, a in enumerate(AXES):
        ax = axes[i]
        ax.plot([0, 1], [0, 1], color="0.6", lw=1, ls="--", label="calibrated")
        for label, rel in curves.items():
            ax.plot(rel["levels"], rel["observed"][a], marker="o", ms=3, label=label)
        ax.set_title(f"axis {a.upper()}")
        ax.set_xlabel("nominal coverage (Gaussian interval)")
        ax.set_xlim(0, 1)
        ax.set_ylim(0, 1)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("observed coverage (test errors)")
    axes[0].legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_per_sample(truth_m: np.ndarray, pred_m: np.ndarray, path: Path, title: str, std_m=None) -> Path:
    """Fig. 5: per test sample, prediction and truth per axis, samples sorted by location."""
    plt = _pyplot()
    order = location_order(truth_m)
    idx = np.arange(order.size)
    fig, axes = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    for i, (ax, name) in enumerate(zip(axes, AXES, strict=True)):
        t = truth_m[order, i] * 1000.0
        p = pred_m[order, i] * 1000.0
        if std_m is not None:
            s = std_m[order, i] * 1000.0
            ax.fill_between(idx, p - 2 * s, p + 2 * s, color="tab:blue", alpha=0.15, lw=0, label="±2σ")
        ax.plot(idx, t, "s", color="tab:red", ms=3, label="measured")
        ax.plot(idx, p, ".", color="tab:blue", ms=4, label="estimated")
        mae = np.mean(np.abs(p - t))
        ax.set_ylabel(f"{name.upper()} (mm)")
        ax.set_title(f"{name.upper()}: MAE {mae:.1f} mm", fontsize=9, loc="left")
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper right", fontsize=8, ncol=3)
    axes[-1].set_xlabel("test sample (sorted by location)")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_planes(truth_m: np.ndarray, pred_m: np.ndarray, path: Path, title: str, frame: str = "") -> Path:
    """Fig. 7: estimated (blue dots) vs measured (red squares) positions in the XY and XZ planes."""
    plt = _pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(11, 5))
    t, p = truth_m * 1000.0, pred_m * 1000.0
    for ax, (a, b) in zip(axes, ((0, 1), (0, 2)), strict=True):
        for k in range(t.shape[0]):
            ax.plot([t[k, a], p[k, a]], [t[k, b], p[k, b]], "-", color="0.7", lw=0.5, zorder=1)
        ax.plot(p[:, a], p[:, b], ".", color="tab:blue", ms=4, label="estimated", zorder=2)
        ax.plot(t[:, a], t[:, b], "s", color="tab:red", ms=5, mfc="none", label="measured", zorder=3)
        ax.set_xlabel(f"{AXES[a].upper()} (mm)")
        ax.set_ylabel(f"{AXES[b].upper()} (mm)")
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(alpha=0.3)
        ax.set_title(f"{AXES[a].upper()}{AXES[b].upper()} plane" + (f" ({frame} frame)" if frame else ""))
    axes[0].legend(loc="best", fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


# ---------------------------------------------------------------------------------------------
# report
