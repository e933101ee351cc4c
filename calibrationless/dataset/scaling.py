"""Which scaling limits a dataset is trained with: a named preset, the limits its meta records, or the default.

The authors' limits for data in their original layout, a folder's own recorded limits, else the paper's Table I;
a preset applies to another feature set by name (the iCub's 13 without boxes take its centre and joint limits).
"""

from __future__ import annotations

from calibrationless.dataset.format import DatasetError
from calibrationless.features import PRESETS, FeatureSet, ScalingLimits, preset


def _for_features(dataset, limits: ScalingLimits, what: str) -> ScalingLimits:
    fs: FeatureSet = getattr(dataset, "feature_set", None) or limits.features
    try:
        return limits.select(fs)
    except ValueError as exc:
        raise DatasetError(f"{dataset.source}: {what} does not fit its feature set '{fs.name}' ({exc}); record "
                           "limits for every feature in meta.json 'scaling'") from None


def choose_scaling(dataset, name: str | None) -> ScalingLimits:
    """``--scaling`` by preset name; by default the authors' limits for original-layout data, the
    dataset's own recorded limits (``meta.json`` ``scaling``) for a folder, else the paper's Table I.
    The limits are those of the dataset's features, by name."""
    if name is not None and name != "meta":
        return _for_features(dataset, preset(name), f"--scaling {name}")
    recorded = dataset.meta.get("scaling") if isinstance(dataset.meta, dict) else None
    if recorded:
        try:
            limits = ScalingLimits.from_dict(recorded)
        except ValueError as exc:
            raise DatasetError(f"{dataset.source}: meta.json 'scaling' is not valid ({exc})") from None
        return _for_features(dataset, limits, "meta.json 'scaling'")
    if name == "meta":
        raise DatasetError(f"{dataset.source}: --scaling meta, but meta.json records no scaling limits")
    if dataset.meta.get("format") == "original":
        return _for_features(dataset, preset("authors"), "the 'authors' scaling")
    return _for_features(dataset, preset("paper"), "the default 'paper' scaling")


def scaling_candidates(dataset) -> list[tuple[str, ScalingLimits]]:
    """Every limit set ``--scaling`` can name for ``dataset`` (those covering its features): the
    presets, and ``meta`` where recorded."""
    named = list(PRESETS.items())
    recorded = dataset.meta.get("scaling") if isinstance(dataset.meta, dict) else None
    if recorded:
        try:
            named.append(("meta", ScalingLimits.from_dict(recorded)))
        except ValueError:
            pass  # choose_scaling reports a broken record where it is asked for
    fs = getattr(dataset, "feature_set", None)
    out = []
    for key, limits in named:
        try:
            out.append((key, limits if fs is None else limits.select(fs)))
        except ValueError:
            continue  # limits for other features: not a candidate for this dataset
    return out
