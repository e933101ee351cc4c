"""``collect-rp --learn``'s observer: stored rows in, one update per finished reference point."""

from __future__ import annotations

import json
from types import SimpleNamespace

import numpy as np
from runtime_fixtures import SCALING, synthetic_dataset

from calibrationless.features import FEATURE_NAMES, TARGET_NAMES
from calibrationless.runtime import Localiser
from tools.learn_online import ONLINE_MODEL_FILE, LearnWhileCollecting, chain, describe


def test_observer_learns_after_every_reference_point(tmp_path):
    ds = synthetic_dataset(n=90, n_rp=9)
    (tmp_path / "meta.json").write_text(json.dumps({"scaling": SCALING.to_dict()}))
    held = ds.subset(np.flatnonzero(ds.rp_id == 0))
    learn = LearnWhileCollecting(tmp_path, "mlp-adam", held, steps=3, first_steps=10)
    calls = []
    observe = chain(calls.append, None, learn)
    order = np.argsort(ds.rp_id, kind="stable")
    for i in order[ds.rp_id[order] != 0]:
        row = {"rp_id": int(ds.rp_id[i])}
        row.update(zip(FEATURE_NAMES, ds.features[i].tolist(), strict=True))
        row.update(zip(TARGET_NAMES, ds.targets_m[i].tolist(), strict=True))
        observe(SimpleNamespace(row=row))
    figures = learn.close()
    assert len(calls) == int((ds.rp_id != 0).sum())
    assert figures["updates"] >= 1 and not figures["errors"]
    assert set(figures["final_mae_mm"]) == {"x", "y", "z"}
    loc = Localiser.load(tmp_path / ONLINE_MODEL_FILE)
    assert loc.meta["online"]["n_samples"] == len(calls)
    assert "updates" in describe(figures)
    assert chain(None) is None
