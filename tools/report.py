"""Reports of the reach trials: the summary per localiser, its Markdown table and report, figures and video.

Figures are drawn with matplotlib's Agg backend (imported only when drawn); the video is written with
imageio-ffmpeg's H.264 where it is there, else OpenCV's mp4v.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

log = logging.getLogger("reach-demo")

SUCCESS_MM = 10.0  # a reach within this palm-to-block distance counts as a success

# a trial record: ``tools.reach_demo.TrialRecord`` (typed loosely: this module is below the command)
TrialRecord = Any


def _fmt_point(p: Sequence[float]) -> str:
    return "(" + ", ".join(f"{v:.3f}" for v in p) + ")"


def _nanmedian(values: Sequence[float]) -> float:
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    return float(np.median(v)) if v.size else float("nan")


def summarise(records: Sequence[TrialRecord]) -> dict:
    """Per localiser: trials, success within 10 mm, median / p95 final distance, contacts, ..."""
    out: dict = {}
    for kind in dict.fromkeys(r.localiser for r in records):
        rs = [r for r in records if r.localiser == kind]
        final = np.array([r.final_mm for r in rs])
        part = {
            "trials": len(rs),
            "success_rate_10mm": float(np.mean(final <= SUCCESS_MM)) if rs else float("nan"),
            "median_final_mm": float(np.median(final)) if rs else float("nan"),
            "p95_final_mm": float(np.percentile(final, 95)) if rs else float("nan"),
            "true_contacts": int(sum(r.true_contacts for r in rs)),
            "trials_with_contact": int(sum(r.true_contacts > 0 for r in rs)),
            "retreat_contacts": int(sum(r.retreat_contacts for r in rs)),
            "retreats_stopped": int(sum(r.retreat_ok is False for r in rs)),
            "palm_touched_block": int(sum(r.palm_touched_block for r in rs)),
            "table_contacts": int(sum(r.table_contacts for r in rs)),
            "outcomes": {o: sum(r.outcome == o for r in rs) for o in dict.fromkeys(r.outcome for r in rs)},
            "median_localiser_mm": float(np.nanmedian([r.localiser_mm for r in rs])) if rs else float("nan"),
            "median_arm_model_mm": float(np.nanmedian([r.arm_model_mm for r in rs])) if rs else float("nan"),
            "median_controller_mm": float(np.nanmedian([r.controller_mm for r in rs])) if rs else float("nan"),
            "median_nominal_arm_mm": _nanmedian([r.nominal_arm_mm for r in rs]),
            "hand_corrected_trials": int(sum(r.hand_offset_mm is not None for r in rs)),
            "median_tick_ms": float(np.nanmedian([r.tick_ms_median for r in rs])) if rs else float("nan"),
        }
        track = [r.tracking_last_s_mm for r in rs if r.tracking_last_s_mm is not None and r.reach_s is not None]
        if track:
            part["tracking_trials"] = len(track)
            part["tracking_last_s_mm_median"] = float(np.median(track))
            part["tracking_last_s_mm_p95"] = float(np.percentile(track, 95))
        out[kind.replace("-", "_")] = part
    return out


def plot_results(out_dir: Path, records: Sequence[TrialRecord]) -> list[Path]:
    """The final-error histogram and the error-over-time plot (matplotlib, Agg)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    kinds = list(dict.fromkeys(r.localiser for r in records))
    fig, ax = plt.subplots(figsize=(7, 4))
    finals = [np.array([r.final_mm for r in records if r.localiser == k]) for k in kinds]
    top = max([float(np.max(f)) for f in finals if f.size] + [SUCCESS_MM * 2])
    bins = np.linspace(0.0, min(top, 80.0), 33)
    for k, f in zip(kinds, finals, strict=True):
        ax.hist(np.clip(f, 0, bins[-1]), bins=bins, alpha=0.5, label=f"{k} (median {np.median(f):.1f} mm)")
    ax.axvline(SUCCESS_MM, color="k", ls="--", lw=1)
    ax.set_xlabel("final palm-to-block distance (mm, true world)")
    ax.set_ylabel("trials")
    ax.legend(fontsize=8)
    fig.tight_layout()
    p1 = out_dir / "final_error_hist.png"
    fig.savefig(p1, dpi=110)
    plt.close(fig)
    paths.append(p1)
    fig, axes = plt.subplots(1, len(kinds), figsize=(5 * len(kinds), 3.6), squeeze=False)
    for ax, k in zip(axes[0], kinds, strict=True):
        for r in (r for r in records if r.localiser == k):
            if r.series_t_s:
                ax.plot(r.series_t_s, r.series_true_mm, lw=0.7, alpha=0.6)
        ax.axhline(SUCCESS_MM, color="k", ls="--", lw=1)
        ax.set_yscale("log")
        ax.set_xlabel("time since the reach began (s)")
        ax.set_ylabel("palm-to-block (mm)")
        ax.set_title(k)
    fig.tight_layout()
    p2 = out_dir / "error_over_time.png"
    fig.savefig(p2, dpi=110)
    plt.close(fig)
    paths.append(p2)
    return paths


def write_video(path: Path, frames: Sequence[np.ndarray], fps: float = 10.0) -> Path | None:
    """An MP4 of BGR frames (imageio-ffmpeg's H.264, else OpenCV's mp4v)."""
    if not frames:
        return None
    h, w = frames[0].shape[:2]
    try:
        import imageio_ffmpeg

        writer = imageio_ffmpeg.write_frames(str(path), (w, h), fps=fps, codec="libx264", pix_fmt_in="rgb24",
                                             quality=6, macro_block_size=8)
        writer.send(None)
        for f in frames:
            writer.send(np.ascontiguousarray(f[:, :, ::-1]))
        writer.close()
        return path
    except Exception as exc:  # no ffmpeg binary, or it refused: OpenCV's own writer
        log.info("imageio-ffmpeg could not write the video (%s); using OpenCV", exc)
    import cv2

    vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, (w, h))
    for f in frames:
        vw.write(f)
    vw.release()
    return path


def table_rows(summary: dict) -> list[str]:
    lines = ["| localiser | trials | within 10 mm | median (mm) | p95 (mm) | localiser (mm) | arm model (mm) | "
             "controller (mm) | arm-placer contacts | palm on block | outcomes |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for k, s in summary.items():
        outcomes = ", ".join(f"{o} {n}" for o, n in s["outcomes"].items())
        lines.append(f"| {k} | {s['trials']} | {100 * s['success_rate_10mm']:.0f}% | {s['median_final_mm']:.1f} | "
                     f"{s['p95_final_mm']:.1f} | {s['median_localiser_mm']:.1f} | {s['median_arm_model_mm']:.1f} | "
                     f"{s['median_controller_mm']:.1f} | {s['true_contacts']} | {s['palm_touched_block']} | "
                     f"{outcomes} |")
    return lines


def write_report(out_dir: Path, summary: dict, records: Sequence[TrialRecord], meta: dict,
                 figures: Sequence[Path], video: Path | None) -> Path:
    lines = [
        "# Reach demo",
        "",
        f"Robot instance seed {meta.get('seed')}, {meta.get('trials')} trial(s) per localiser"
        + (", the block moving during the reach" if meta.get("moving") else "") + ".",
        "",
        "Palm-to-block distance: the hand's grasp point (half a block above the palm's centre) to the block's",
        "centre, in the simulator's true world. It is split into the localiser's error (final estimate to the",
        "true block), the arm model's error (true grasp point to the model's, same joints; the model is the",
        "nominal one plus the hand correction, the offset between the hand's marker as the cameras place it and",
        "as the nominal model puts it) and what the controller left (the model's grasp point to the estimate).",
        "Contacts: arm against placer (the palm on the block is the goal and is counted apart).",
        "",
        f"Hand correction: {'on' if meta.get('hand_correction', True) else 'off'}.",
        "",
        *table_rows(summary),
        "",
    ]
    for k, s in summary.items():
        if "tracking_last_s_mm_median" in s:
            lines.append(f"- {k}: tracking error during the last second, median {s['tracking_last_s_mm_median']:.1f} "
                         f"mm, p95 {s['tracking_last_s_mm_p95']:.1f} mm")
    if meta.get("reachability"):
        lines += ["", "## Reachability", ""]
        for name, m in meta["reachability"].items():
            lines.append(f"- {name}: accuracy {m['accuracy']:.3f}, precision {m['precision']:.3f}, "
                         f"recall {m['recall']:.3f}")
    lines += ["", "## Figures", ""]
    lines += [f"![{f.stem}]({f.name})" for f in figures]
    if video is not None:
        lines += ["", f"Video of trial 0: [{video.name}]({video.name})"]
    lines += ["", "## Trials", "", "| # | localiser | placement (m) | outcome | final (mm) | contacts |",
              "|---|---|---|---|---|---|"]
    for r in records:
        lines.append(f"| {r.index} | {r.localiser} | {_fmt_point(r.placement_m)} | {r.outcome} | {r.final_mm:.1f} | "
                     f"{', '.join(r.contact_links) or '-'} |")
    path = out_dir / "report.md"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path
