"""Which scaling limits a dataset is trained with: a named preset, the limits its meta records, or the default.

The authors' limits for data in their original layout, a folder's own recorded limits, else the paper's Table I.
"""

from __future__ import annotations

from calibrationless.dataset.format import DatasetError
from calibrationless.features import PRESETS, ScalingLimits, preset


def choose_scaling(dataset, name: str | None) -> ScalingLimits:
    """``--scaling`` by preset name; by default the authors' limits for original-layout data, the
    dataset's own recorded limits (``meta.json`` ``scaling``) for a folder, else the paper's Table I."""
    if name is not None and name != "meta":
        return preset(name)
    recorded = dataset.meta.get("scaling") if isinstance(dataset.meta, dict) else None
    if recorded:
        try:
            return ScalingLimits.from_dict(recorded)
        except ValueError as exc:
            raise DatasetError(f"{dataset.source}: meta.json 'scaling' is not valid ({exc})") from None
    if name == "meta":
        raise DatasetError(f"{dataset.source}: --scaling meta, but meta.json records no scaling limits")
    if dataset.meta.get("format") == "original":
        return preset("authors")
    return preset("paper")


def scaling_candidates(dataset) -> list[tuple[str, ScalingLimits]]:
    """Every limit set ``--scaling`` can name for ``dataset``: the presets, and ``meta`` where recorded."""
    out = list(PRESETS.items())
    recorded = dataset.meta.get("scaling") if isinstance(dataset.meta, dict) else None
    if recorded:
        try:
            out.append(("meta", ScalingLimits.from_dict(recorded)))
        except ValueError:
            pass  # choose_scaling reports a broken record where it is asked for
    return out
