"""The report: the paper's Table III beside ours, coverage and reachability tables and the figures,
as a folder with ``report.md``; and ``metrics.json`` in plain JSON."""

from __future__ import annotations

import json
import logging
import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from calibrationless.evaluate import GAUSSIAN_COVERAGE, PAPER_TABLE_III_MM, ExperimentResult
from calibrationless.features import AXES
from calibrationless.figures import (
    have_matplotlib,
    plot_hidden_sweep,
    plot_per_sample,
    plot_planes,
    plot_reliability,
    slug,
)

log = logging.getLogger(__name__)


def _fmt(v: float, digits: int = 1) -> str:
    return "–" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.{digits}f}"


def _data_notes(dataset) -> list[str]:
    if dataset is None:
        return []
    t = dataset.targets_m * 1000.0
    spans = ", ".join(
        f"{a.upper()} {t[:, i].min():.0f}..{t[:, i].max():.0f} mm (span {np.ptp(t[:, i]):.0f})"
        for i, a in enumerate(AXES)
    )
    return [
        f"Data: `{dataset.source}`, {len(dataset)} samples at {dataset.n_reference_points} reference points, "
        f"fingerprint `{dataset.fingerprint()[:16]}`; targets in the {dataset.meta.get('frame', '?')} frame.",
        f"Target ranges: {spans}. An axis with a wider spread of positions is harder to pin down in mm.",
    ]


def write_report(
    out_dir: str | Path,
    results: Sequence[ExperimentResult],
    *,
    dataset=None,
    sweep: dict | None = None,
    reach: dict | None = None,
    evaluation: dict | None = None,
    title: str = "Localiser report",
    notes: Sequence[str] = (),
    compare_paper: bool = True,
) -> Path:
    """``out_dir/report.md`` and its PNG figures; returns the path of report.md."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    figures = have_matplotlib()
    notes = list(notes)
    if not figures:
        notes.append("Figures need matplotlib (the 'plots' extra: pip install '.[plots]'); this report has none.")
    lines = [f"# {title}", ""]
    lines += _data_notes(dataset)
    lines.append("")
    frame = dataset.meta.get("frame", "") if dataset is not None else ""

    if results:
        lines += ["## Table III: mean absolute error per axis (mm)", ""]
        header = ["", "paper (ANN-3D)"] if compare_paper else [""]
        header += [f"{r.label}, {r.split} split" for r in results]
        lines.append("| " + " | ".join(header) + " |")
        lines.append("|" + "---|" * len(header))
        mets = [r.metrics() for r in results]
        for a in AXES:
            row = [f"Average error {a.upper()}"]
            if compare_paper:
                row.append(_fmt(PAPER_TABLE_III_MM[a]))
            row += [f"{_fmt(m['mae_mm'][a])} ({_fmt(m['mae_mm_min'][a])}–{_fmt(m['mae_mm_max'][a])})" for m in mets]
            lines.append("| " + " | ".join(row) + " |")
        rows = [
            ("Euclidean mean", "–", [_fmt(m["euclidean_mm"]) for m in mets]),
            ("runs (split seeds × runs)", "10", [f"{len(r.seeds)} × {r.runs}" for r in results]),
            ("train / test samples", "80% / 20%", [f"{r.n_train} / {r.n_test}" for r in results]),
            ("test samples at an RP seen in training", "–", [_fmt(100 * r.rp_overlap, 0) + "%" for r in results]),
            ("training time (s, all runs)", "–", [_fmt(r.train_seconds) for r in results]),
        ]
        for name, paper_val, vals in rows:
            row = [name] + ([paper_val] if compare_paper else []) + vals
            lines.append("| " + " | ".join(row) + " |")
        lines += ["", "Values are the mean over runs with (min–max) across runs.", ""]

        ens = [(r, m) for r, m in zip(results, mets, strict=True) if "coverage_1sigma" in m]
        if ens:
            lines += [
                "## Uncertainty calibration",
                "",
                "Fraction of test errors inside the predicted ±1σ and ±2σ bands, per axis "
                f"(a calibrated Gaussian gives {GAUSSIAN_COVERAGE['1sigma']:.3f} "
                f"and {GAUSSIAN_COVERAGE['2sigma']:.3f}).",
                "",
                "| result | 1σ X | 1σ Y | 1σ Z | 2σ X | 2σ Y | 2σ Z |",
                "|---|---|---|---|---|---|---|",
            ]
            curves: dict[str, dict] = {}
            for r, m in ens:
                c1, c2 = m["coverage_1sigma"], m["coverage_2sigma"]
                vals = [_fmt(c1[a], 3) for a in AXES] + [_fmt(c2[a], 3) for a in AXES]
                saved = m.get("saved_model_test", {})
                what = saved.get("coverage_of", "ensemble spread")
                lines.append(f"| {r.label}, {r.split} ({what}) | " + " | ".join(vals) + " |")
                if "coverage_1sigma_raw_spread" in saved:
                    raw1, raw2 = saved["coverage_1sigma_raw_spread"], saved["coverage_2sigma_raw_spread"]
                    vals = [_fmt(raw1[a], 3) for a in AXES] + [_fmt(raw2[a], 3) for a in AXES]
                    label = f"{r.label}, {r.split} (raw ensemble spread, saved model)"
                    lines.append(f"| {label} | " + " | ".join(vals) + " |")
                if "reliability" in saved:
                    curves[f"{r.label}, {r.split}"] = saved["reliability"]
            lines.append("")
            cal_notes = [m["saved_model_test"].get("coverage_radius") for _, m in ens if "saved_model_test" in m]
            if any(c is not None for c in cal_notes):
                lines += ["The calibrated sigma was fitted on held-out reference-point folds of each training set "
                          "(never on the test set); the 3-D radius aims at 95 % of the error vectors: observed "
                          + ", ".join(_fmt(c, 3) for c in cal_notes if c is not None) + ".", ""]
            if curves and figures:
                fig = plot_reliability(curves, out / "reliability.png")
                lines += ["Reliability: observed share of test errors inside the nominal Gaussian interval.", "",
                          f"![reliability]({fig.name})", ""]

    if evaluation is not None:
        lines += ["## Evaluation", "", "| metric | value |", "|---|---|"]
        for a in AXES:
            lines.append(f"| MAE {a.upper()} (mm) | {_fmt(evaluation['mae_mm'][a])} |")
        lines.append(f"| Euclidean mean (mm) | {_fmt(evaluation['euclidean_mm'])} |")
        lines.append(f"| samples | {evaluation['n']} |")
        lines.append(f"| extrapolated (outside the scaling limits) | {evaluation['n_extrapolated']} |")
        for key in ("coverage_1sigma", "coverage_2sigma", "coverage_1sigma_raw_spread", "coverage_2sigma_raw_spread"):
            if key in evaluation:
                lines.append(f"| {key} X/Y/Z | " + " / ".join(_fmt(evaluation[key][a], 3) for a in AXES) + " |")
        if "coverage_radius" in evaluation:
            lines.append(f"| errors inside the 3-D radius | {_fmt(evaluation['coverage_radius'], 3)} |")
        lines.append("")
        if "reliability" in evaluation and figures:
            fig = plot_reliability({evaluation.get("coverage_of", "sigma"): evaluation["reliability"]},
                                   out / "reliability.png")
            lines += ["Reliability: observed share of errors inside the nominal Gaussian interval "
                      f"({evaluation.get('coverage_of', 'sigma')}).", "", f"![reliability]({fig.name})", ""]

    if sweep is not None and figures:
        fig4 = plot_hidden_sweep(sweep, out / "fig4_hidden_sweep.png")
        best_i = int(np.argmin(sweep["mean_mm"]))
        lines += [
            "## Fig. 4: hidden-layer size",
            "",
            f"Axis {sweep['axis'].upper()}, {sweep['runs']} runs per size, {sweep['epochs']} epochs, "
            f"{sweep['split']} split; lowest mean error {sweep['mean_mm'][best_i]:.1f} mm with "
            f"{sweep['sizes'][best_i]} hidden units (the paper: about 8 mm with 10, on a reduced one-axis set).",
            "",
            f"![Fig. 4]({fig4.name})",
            "",
        ]

    shown = [r for r in results if r.truth_m is not None and r.pred_m is not None] if figures else []
    if shown:
        lines += ["## Fig. 5: per-sample estimates, sorted by location", ""]
        for r in shown:
            name = f"fig5_{slug(r.label)}_{r.split}.png"
            plot_per_sample(r.truth_m, r.pred_m, out / name, f"{r.label}, {r.split} split (test set)", r.std_m)
            lines += [f"![Fig. 5, {r.label}, {r.split}]({name})", ""]
        lines += ["## Fig. 7: estimated vs measured positions", ""]
        for r in shown:
            name = f"fig7_{slug(r.label)}_{r.split}.png"
            plot_planes(r.truth_m, r.pred_m, out / name, f"{r.label}, {r.split} split (test set)", frame)
            lines += [f"![Fig. 7, {r.label}, {r.split}]({name})", ""]

    if reach is not None:
        lines += ["## Reachability classifier", ""]
        lab = reach.get("labels", {})
        if lab.get("kind") == "distance":
            c = ", ".join(f"{v:.3f}" for v in lab["centre_m"])
            lines.append(f"Labels: reachable when closer than {lab['radius_m']:.2f} m to ({c}) m.")
        else:
            lines.append(f"Labels: {lab}.")
        lines += [
            "",
            f"{reach['runs']} run(s), {reach['split']} split, {reach['n_train']} / {reach['n_test']} samples, "
            f"{100 * reach['positive_rate_test']:.0f}% of test samples reachable.",
            "",
            "| | accuracy | precision | recall |",
            "|---|---|---|---|",
        ]
        lines.append(
            "| per run, mean (min–max) | "
            + " | ".join(
                f"{_fmt(reach[k], 3)} ({_fmt(reach[k + '_min'], 3)}–{_fmt(reach[k + '_max'], 3)})"
                for k in ("accuracy", "precision", "recall")
            )
            + " |"
        )
        comb = reach["combined"]
        lines.append(
            "| all runs averaged | " + " | ".join(_fmt(comb[k], 3) for k in ("accuracy", "precision", "recall")) + " |"
        )
        lines.append("")

    if notes:
        lines += ["## Notes", ""]
        lines += [f"- {n}" for n in notes]
        lines.append("")
    path = out / "report.md"
    path.write_text("\n".join(lines))
    log.info("report written to %s", path)
    return path


def original_data_notes(results: Sequence[ExperimentResult]) -> list[str]:
    """How to read our numbers against the paper's on the authors' data."""
    notes = [
        "Axes: X, Y, Z here are the dataset's target columns, in the Katana frame (the frame of the paper's "
        "Fig. 7). The paper's Table III does not name its frame; if its X, Y, Z were iCub-root axes, the "
        "per-axis comparison would pair different directions, and only the Euclidean error would compare.",
        "Output unit: the paper's text describes a sigmoid output; the authors' saved networks have a linear "
        "output, which the `paper` recipe uses (`paper-sigmoid-out` is the text's variant).",
    ]
    rand = [r for r in results if r.split == "random"]
    if rand:
        notes.append(
            f"Split leakage: with the paper's random split, {100 * rand[0].rp_overlap:.0f}% of test samples sit at a "
            "reference point that is also in the training set, so the random split measures interpolation between "
            "seen positions. The `rp` split holds whole reference points out: it measures what a deployed "
            "localiser faces at a new position."
        )
    return notes


def _json_ready(value):
    """Plain JSON: NaN and infinities become null, numpy values Python ones, private keys dropped."""
    if isinstance(value, dict):
        return {str(k): _json_ready(v) for k, v in value.items() if not str(k).startswith("_")}
    if isinstance(value, (list, tuple)):
        return [_json_ready(v) for v in value]
    if isinstance(value, np.ndarray):
        return _json_ready(value.tolist())
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, Path):
        return str(value)
    return value


def write_metrics(path: str | Path, metrics: dict) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(_json_ready(metrics), indent=2, sort_keys=True, allow_nan=False) + "\n")
    return path
