"""The reachability classifier: labels, metrics, training on a synthetic case, files, runtime."""

from __future__ import annotations

import numpy as np
import pytest
from runtime_fixtures import SCALING, synthetic_dataset

from calibrationless.dataset import make_split
from calibrationless.modelfile import ModelFileError
from calibrationless.reachability import (
    ColumnLabeller,
    DistanceLabeller,
    Reachability,
    classification_metrics,
    load_reachability,
    run_reachability,
    save_reachability,
    train_reachability,
)

CENTRE = (0.35, -0.15, -0.70)  # the middle of the synthetic workspace


def test_reach_distance_labels_use_the_centre_and_radius():
    lab = DistanceLabeller(centre_m=(1.0, 0.0, 0.0), radius_m=0.60)
    t = np.array([[1.0, 0.0, 0.0], [1.0, 0.59, 0.0], [1.0, 0.0, 0.61], [0.0, 0.0, 0.0]])
    assert lab.labels_for_targets(t).tolist() == [1.0, 1.0, 0.0, 0.0]
    assert lab.describe() == {"kind": "distance", "centre_m": [1.0, 0.0, 0.0], "radius_m": 0.6}
    with pytest.raises(ValueError, match="radius"):
        DistanceLabeller(radius_m=0.0)


def test_reach_column_labels_refuse_missing_values():
    ds = synthetic_dataset(n=30, n_rp=5, reachable_centre=CENTRE)
    assert ColumnLabeller()(ds).tolist() == ds.reachable.tolist()
    ds.reachable[3] = np.nan
    with pytest.raises(ValueError, match="1 of 30 rows have no 'reachable' label"):
        ColumnLabeller()(ds)


def test_reach_metrics_by_hand():
    prob = np.array([0.9, 0.8, 0.3, 0.6, 0.1, 0.2])
    labels = np.array([1, 1, 1, 0, 0, 0])
    m = classification_metrics(prob, labels)
    assert (m["tp"], m["fp"], m["fn"], m["tn"]) == (2, 1, 1, 2)
    assert m["accuracy"] == pytest.approx(4 / 6)
    assert m["precision"] == pytest.approx(2 / 3)
    assert m["recall"] == pytest.approx(2 / 3)
    none = classification_metrics(np.zeros(3), np.array([1, 0, 1]))
    assert none["precision"] == 0.0 and none["recall"] == 0.0


def test_reach_learns_a_synthetic_sphere(tmp_path):
    ds = synthetic_dataset(n=400, n_rp=60, seed=4)
    labeller = DistanceLabeller(centre_m=CENTRE, radius_m=0.2)
    labels = labeller(ds)
    assert 0.2 < labels.mean() < 0.8  # both classes present
    split = make_split("random", len(ds), 0)
    model, metrics = run_reachability(ds, labeller, SCALING, split, runs=2, seed=0, epochs=300)
    assert metrics["accuracy"] > 0.85, metrics
    assert metrics["precision"] > 0.8 and metrics["recall"] > 0.8, metrics
    assert metrics["labels"] == labeller.describe()
    assert len(model.members) == 2
    # file round trip and the numpy runtime
    path = save_reachability(tmp_path / "reach.json", model)
    back = Reachability.load(path)
    p = back.predict_proba(ds.features)
    np.testing.assert_allclose(p, Reachability(model).predict_proba(ds.features), atol=1e-14)
    assert p.shape == (len(ds),) and np.all((p >= 0) & (p <= 1))
    assert back.predict(ds.features).dtype == bool
    # the probability is the mean of the members' sigmoid outputs
    x = SCALING.scale_features(ds.features)
    want = np.mean([h.forward(x)[:, 0] for h in model.members], axis=0)
    np.testing.assert_allclose(p, want, atol=1e-12)
    assert load_reachability(path).labels == labeller.describe()


def test_reach_trains_with_the_paper_engine():
    ds = synthetic_dataset(n=60, n_rp=10)
    models = train_reachability(ds.features, DistanceLabeller(CENTRE, 0.2)(ds), SCALING, runs=3, epochs=2)
    assert len(models) == 3
    for m in models:
        (h,) = m.members
        assert [w.shape for w in h.weights] == [(21, 10), (10, 1)]
        assert h.activations == ["sigmoid", "sigmoid"]
    with pytest.raises(ValueError, match="labels must be 0 or 1"):
        train_reachability(ds.features, np.full(len(ds), 0.5), SCALING, epochs=1)


def test_reach_file_refuses_tampering(tmp_path):
    ds = synthetic_dataset(n=40, n_rp=8)
    (model,) = train_reachability(ds.features, DistanceLabeller(CENTRE, 0.2)(ds), SCALING, epochs=1)
    path = save_reachability(tmp_path / "r.json", model)
    path.write_text(path.read_text().replace('"threshold": 0.5', '"threshold": 0.1'))
    with pytest.raises(ModelFileError, match="integrity check failed"):
        Reachability.load(path)
