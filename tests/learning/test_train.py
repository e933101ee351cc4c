"""Training: the paper's exact online engine, recipes, reproducibility, torch vs numpy forward."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from portable import assert_close_across_kernels

from calibrationless.features import AUTHORS_SCRIPT, PAPER_TABLE_I
from calibrationless.model import LocaliserModel
from calibrationless.train import (
    BEST,
    PAPER,
    RECIPES,
    _net_rng,
    _online_core,
    _order_rng,
    _pybrain_init,
    coverage,
    data_fingerprint,
    fit,
    hidden_sweep,
    mae_mm,
    predict,
    predict_members,
    predict_torch,
    resolve_recipe,
    train_online_backprop,
)


def _naive_online(X, Y, hidden_sizes, inits, order_rng, epochs, lr, momentum, sigmoid_out):
    """Reference: one network at a time, written straight from the update rule."""
    nets = [[w1.copy(), b1.copy(), w2[:, 0].copy(), b2.copy()] for (w1, b1, w2, b2) in inits]
    vel = [[np.zeros_like(p) for p in net] for net in nets]
    for _ in range(epochs):
        for i in order_rng.permutation(X.shape[0]):
            x = X[i]
            for j, net in enumerate(nets):
                w1, b1, w2, b2 = net
                h = 1.0 / (1.0 + np.exp(-(x @ w1 + b1)))
                y = h @ w2 + b2
                if sigmoid_out:
                    y = 1.0 / (1.0 + np.exp(-y))
                err = Y[i, j] - y
                if sigmoid_out:
                    err = err * y * (1.0 - y)
                dh = err * w2 * h * (1.0 - h)
                grads = [np.outer(x, dh), dh, err * h, err]
                for p, v, g in zip(net, vel[j], grads, strict=True):
                    v *= momentum
                    v += lr * g
                    p += v
    return nets


def _synthetic(n=60, d=5, seed=1):
    rng = np.random.default_rng(seed)
    X = rng.uniform(-1, 1, (n, d))
    Y = np.stack([0.6 * np.sin(2 * X[:, 0]), X[:, 1] * X[:, 2], 0.5 * X[:, 3] - 0.3 * X[:, 4] ** 2], axis=1)
    return X, Y


@pytest.mark.parametrize("sigmoid_out", [False, True])
def test_online_engine_equals_reference_update_rule(sigmoid_out):
    X, Y = _synthetic()
    Y = (Y + 1.0) / 2.0 if sigmoid_out else Y
    heads = train_online_backprop(X, Y, 4, "sigmoid" if sigmoid_out else "linear", runs=2, seed=3, epochs=6)
    inits = [_pybrain_init(_net_rng(3, r, c), X.shape[1], 4, "pybrain") for r in range(2) for c in range(3)]
    ref = _naive_online(X, np.tile(Y, 2), [4] * 6, inits, _order_rng(3), 6, 0.35, 0.1, sigmoid_out)
    assert [h.axes for h in heads] == [(0,), (1,), (2,), (0,), (1,), (2,)]
    for h, (w1, b1, w2, b2) in zip(heads, ref, strict=True):
        np.testing.assert_allclose(h.weights[0], w1, atol=1e-12)
        np.testing.assert_allclose(h.biases[0], b1, atol=1e-12)
        np.testing.assert_allclose(h.weights[1][:, 0], w2, atol=1e-12)
        np.testing.assert_allclose(h.biases[1], b2, atol=1e-12)
        assert h.activations == ["sigmoid", "sigmoid" if sigmoid_out else "linear"]


def test_online_engine_mixed_hidden_sizes_equals_reference():
    X, Y = _synthetic(n=30)
    sizes = [1, 3, 6]
    inits = [_pybrain_init(_net_rng(5, 0, s), X.shape[1], s, "pybrain") for s in sizes]
    got = _online_core(X, Y, sizes, inits, False, _order_rng(5), 4, 0.35, 0.1)
    ref = _naive_online(X, Y, sizes, inits, _order_rng(5), 4, 0.35, 0.1, False)
    for (w1, b1, w2, b2), (rw1, rb1, rw2, rb2) in zip(got, ref, strict=True):
        np.testing.assert_allclose(w1, rw1, atol=1e-12)
        np.testing.assert_allclose(b1, rb1, atol=1e-12)
        np.testing.assert_allclose(w2[:, 0], rw2, atol=1e-12)
        np.testing.assert_allclose(b2, rb2, atol=1e-12)


def test_online_backprop_learns_a_known_function():
    X, Y = _synthetic(n=200, d=5, seed=2)
    before = train_online_backprop(X, Y, 10, runs=1, seed=0, epochs=0)
    after = train_online_backprop(X, Y, 10, runs=1, seed=0, epochs=150, lr=0.05, momentum=0.1)
    mse_before = np.mean([(h.forward(X)[:, 0] - Y[:, h.axes[0]]) ** 2 for h in before])
    mse_after = np.mean([(h.forward(X)[:, 0] - Y[:, h.axes[0]]) ** 2 for h in after])
    assert mse_after < 0.01 < mse_before


def test_online_backprop_classifier_shape_for_labels():
    rng = np.random.default_rng(0)
    X = rng.uniform(-1, 1, (120, 4))
    labels = (X[:, 0] + 0.5 * X[:, 1] > 0).astype(float)
    heads = train_online_backprop(X, labels, 6, "sigmoid", runs=3, seed=1, epochs=60)
    assert len(heads) == 3 and all(h.axes == (0,) for h in heads)
    for h in heads:
        p = h.forward(X)[:, 0]
        assert np.all((p > 0) & (p < 1))
        assert np.mean((p > 0.5) == (labels > 0.5)) > 0.9


def test_online_backprop_rejects_bad_input():
    X, Y = _synthetic(n=10)
    with pytest.raises(ValueError, match="NaN"):
        train_online_backprop(np.where(X > 0.9, np.nan, X), Y, 3, epochs=1)
    with pytest.raises(ValueError, match="output_activation"):
        train_online_backprop(X, Y, 3, "tanh", epochs=1)
    with pytest.raises(ValueError, match=r"\(N, d\)"):
        train_online_backprop(X, Y[:5], 3, epochs=1)


def test_paper_recipe_is_the_papers():
    r = resolve_recipe("paper")
    assert r is PAPER
    assert (r.engine, r.per_axis, r.hidden, r.activation, r.output_activation) == (
        "online",
        True,
        (10,),
        "sigmoid",
        "linear",
    )
    assert (r.lr, r.momentum, r.epochs, r.init, r.input_transform) == (0.35, 0.1, 2000, "pybrain", "scaled21")
    s = RECIPES["paper-sigmoid-out"]
    assert s.output_activation == "sigmoid"
    same = dataclasses.replace(s, name="paper", description="", output_activation="linear")
    assert same == dataclasses.replace(r, description="")
    assert resolve_recipe("best") is RECIPES[BEST]
    with pytest.raises(ValueError, match="unknown recipe"):
        resolve_recipe("nope")


def _toy_dataset(n=80, seed=0):
    """Raw features inside the authors' limits with targets a smooth function of them."""
    rng = np.random.default_rng(seed)
    lo = np.asarray(AUTHORS_SCRIPT.feature_min)
    hi = np.asarray(AUTHORS_SCRIPT.feature_max)
    f = lo + (hi - lo) * rng.uniform(0.2, 0.8, (n, 21))
    z = AUTHORS_SCRIPT.scale_features(f)
    t = np.stack(
        [0.35 + 0.1 * np.tanh(z[:, 0] + z[:, 16]), -0.1 + 0.2 * z[:, 1] * z[:, 15], 0.05 * np.sin(2 * z[:, 12])], axis=1
    )
    return f, t


def test_fit_paper_model_shape_and_metadata():
    f, t = _toy_dataset()
    models = fit("paper", f, t, AUTHORS_SCRIPT, seed=4, runs=2, epochs=2)
    assert len(models) == 2
    for r, m in enumerate(models):
        assert isinstance(m, LocaliserModel)
        assert len(m.members) == 1 and [h.axes for h in m.members[0]] == [(0,), (1,), (2,)]
        for h in m.members[0]:
            assert [w.shape for w in h.weights] == [(21, 10), (10, 1)]
            assert h.activations == ["sigmoid", "linear"]
        assert m.input_transform == "scaled21"
        assert m.recipe["name"] == "paper" and m.recipe["init"] == "pybrain"
        assert m.recipe["lr"] == 0.35 and m.recipe["momentum"] == 0.1 and m.recipe["epochs"] == 2
        assert m.recipe["seed"] == 4 and m.recipe["run"] == r
        assert m.data_fingerprint == data_fingerprint(f, t)
    # runs differ (different initial weights)
    assert not np.allclose(models[0].members[0][0].weights[0], models[1].members[0][0].weights[0])


def test_fingerprint_matches_dataset_fingerprint():
    from calibrationless.dataset import Dataset

    f, t = _toy_dataset(n=12)
    n = f.shape[0]
    ds = Dataset(f, t, np.zeros(n, int), np.arange(n), np.full(n, np.nan), np.full(n, np.nan))
    assert data_fingerprint(f, t) == ds.fingerprint()


def test_sigmoid_output_variant_maps_back_to_target_scaling():
    f, t = _toy_dataset()
    (m,) = fit("paper-sigmoid-out", f, t, AUTHORS_SCRIPT, seed=0, runs=1, epochs=3)
    for h in m.members[0]:
        assert h.activations == ["sigmoid", "sigmoid", "linear"]
        np.testing.assert_array_equal(h.weights[2], [[2.0]])
        np.testing.assert_array_equal(h.biases[2], [-1.0])
        out = h.forward(AUTHORS_SCRIPT.scale_features(f))
        assert np.all((out > -1) & (out < 1))


def test_same_seed_same_model_other_seed_other_model():
    f, t = _toy_dataset()
    a = fit("paper", f, t, AUTHORS_SCRIPT, seed=7, epochs=3)[0]
    b = fit("paper", f, t, AUTHORS_SCRIPT, seed=7, epochs=3)[0]
    c = fit("paper", f, t, AUTHORS_SCRIPT, seed=8, epochs=3)[0]
    for ha, hb in zip(a.members[0], b.members[0], strict=True):
        for wa, wb in zip(ha.weights + ha.biases, hb.weights + hb.biases, strict=True):
            np.testing.assert_array_equal(wa, wb)
    assert not np.allclose(a.members[0][0].weights[0], c.members[0][0].weights[0])
    # the first run does not depend on how many runs were trained alongside it; the engine's
    # matrices are wider with 3 runs, so BLAS may sum in another order: equal to a few ulp
    d = fit("paper", f, t, AUTHORS_SCRIPT, seed=7, runs=3, epochs=3)[0]
    for ha, hd in zip(a.members[0], d.members[0], strict=True):
        for wa, wd in zip(ha.weights + ha.biases, hd.weights + hd.biases, strict=True):
            assert_close_across_kernels(wd, wa)


def test_same_seed_same_model_torch_recipe():
    f, t = _toy_dataset()
    a = fit("best", f, t, AUTHORS_SCRIPT, seed=2, epochs=5)[0]
    b = fit("best", f, t, AUTHORS_SCRIPT, seed=2, epochs=5)[0]
    for ma, mb in zip(a.members, b.members, strict=True):
        for ha, hb in zip(ma, mb, strict=True):
            for wa, wb in zip(ha.weights, hb.weights, strict=True):
                np.testing.assert_array_equal(wa, wb)


@pytest.mark.parametrize("name", ["paper", "paper-sigmoid-out", "best"])
def test_torch_forward_equals_numpy_heads(name):
    f, t = _toy_dataset()
    (m,) = fit(name, f, t, AUTHORS_SCRIPT, seed=1, epochs=4)
    mean, _ = predict(m, f)
    np.testing.assert_allclose(predict_torch(m, f), mean, atol=1e-6, rtol=0)


def test_torch_recipe_learns_a_smooth_function():
    f, t = _toy_dataset(n=300, seed=3)
    # the toy boxes are not geometric (centre != corner + size / 2), so use plain scaled inputs
    rec = dataclasses.replace(RECIPES["mlp-adam"], ensemble=2)
    (m,) = fit(rec, f[:240], t[:240], AUTHORS_SCRIPT, seed=0, epochs=400)
    mean, std = predict(m, f[240:])
    base = mae_mm(np.broadcast_to(t[:240].mean(0), t[240:].shape), t[240:])
    got = mae_mm(mean, t[240:])
    assert all(got[a] < 0.6 * base[a] for a in "xyz"), (got, base)
    assert predict_members(m, f[240:]).shape == (2, 60, 3)
    assert np.all(std > 0)


def test_every_recipe_trains_briefly():
    f, t = _toy_dataset(n=40)
    for name, rec in RECIPES.items():
        (m,) = fit(rec, f, t, AUTHORS_SCRIPT, seed=0, epochs=2)
        assert len(m.members) == rec.ensemble, name
        mean, std = predict(m, f)
        assert mean.shape == (40, 3) and np.all(np.isfinite(mean)), name


def test_fit_rejects_bad_input():
    f, t = _toy_dataset(n=10)
    with pytest.raises(ValueError, match=r"\(N, 21\)"):
        fit("paper", f[:, :20], t, AUTHORS_SCRIPT, seed=0, epochs=1)
    with pytest.raises(ValueError, match="targets"):
        fit("paper", f, t[:, :2], AUTHORS_SCRIPT, seed=0, epochs=1)
    bad = f.copy()
    bad[3, 4] = np.inf
    with pytest.raises(ValueError, match="infinite"):
        fit("paper", bad, t, AUTHORS_SCRIPT, seed=0, epochs=1)


def test_coverage_counts_errors_inside_bands():
    truth = np.zeros((4, 3))
    mean = np.array([[0.5, 0, 0], [1.5, 0, 0], [2.5, 0, 0], [0.0, 3, 0]])
    std = np.ones((4, 3))
    c = coverage(mean, std, truth)
    assert c["1sigma"] == {"x": 0.5, "y": 0.75, "z": 1.0}
    assert c["2sigma"] == {"x": 0.75, "y": 0.75, "z": 1.0}
    with pytest.raises(ValueError):
        coverage(mean, std[:, :2], truth)


def test_hidden_sweep_reports_every_size():
    from calibrationless.dataset import make_split

    f, t = _toy_dataset(n=50)
    split = make_split("random", 50, 0)
    res = hidden_sweep(f, t, PAPER_TABLE_I, split, sizes=[1, 2, 5], runs=3, axis=1, epochs=3)
    assert res["sizes"] == [1, 2, 5] and res["axis"] == "y" and res["runs"] == 3
    for lo, mid, hi, per in zip(res["min_mm"], res["mean_mm"], res["max_mm"], res["per_run_mm"], strict=True):
        assert len(per) == 3 and lo <= mid <= hi
    assert res["n_test"] == 10


def test_paper_recipe_on_original_data_short(original_csv):
    from calibrationless.dataset import load_dataset, make_split

    ds = load_dataset(original_csv)
    split = make_split("random", len(ds), 0)
    f, t = ds.features[split.train], ds.targets_m[split.train]
    models = fit("paper", f, t, AUTHORS_SCRIPT, seed=0, runs=2, epochs=20)
    for m in models:
        got = mae_mm(predict(m, ds.features[split.test])[0], ds.targets_m[split.test])
        # predicting the training mean scores about 90-190 mm per axis; 20 epochs already do much better
        assert all(got[a] < 60.0 for a in "xyz"), got


def test_best_recipe_on_original_data_short(original_csv):
    from calibrationless.dataset import load_dataset, make_split

    ds = load_dataset(original_csv)
    split = make_split("rp", ds.rp_id, 0)
    rec = dataclasses.replace(RECIPES[BEST], ensemble=2)
    (m,) = fit(rec, ds.features[split.train], ds.targets_m[split.train], AUTHORS_SCRIPT, seed=0, epochs=300)
    mean, std = predict(m, ds.features[split.test])
    got = mae_mm(mean, ds.targets_m[split.test])
    assert all(got[a] < 60.0 for a in "xyz"), got
    cov = coverage(mean, std, ds.targets_m[split.test])
    assert all(0.0 <= cov["1sigma"][a] <= cov["2sigma"][a] <= 1.0 for a in "xyz")


def test_standardised_training_is_folded_into_the_heads():
    f, t = _toy_dataset(n=300, seed=5)
    f[:, 13] = 0.0  # a joint that never moved
    rec = dataclasses.replace(
        RECIPES[BEST], ensemble=1, standardize=True, drop_constant_inputs=True, input_noise=0.01, loss="mse",
        input_transform="scaled21",
    )
    (m,) = fit(rec, f[:240], t[:240], AUTHORS_SCRIPT, seed=0, epochs=400)
    (head,) = m.members[0]
    np.testing.assert_array_equal(head.weights[0][13], 0.0)
    moved = f[240:].copy()
    moved[:, 13] = 7.0  # noise on the still joint changes nothing
    np.testing.assert_allclose(predict(m, moved)[0], predict(m, f[240:])[0], atol=1e-12)
    base = mae_mm(np.broadcast_to(t[:240].mean(0), t[240:].shape), t[240:])
    got = mae_mm(predict(m, f[240:])[0], t[240:])
    # a wrong fold of the standardisation would put the estimates far off the targets (x and z are
    # the smooth single-input targets of the toy set; y is a product the short run does not learn)
    assert all(got[a] < 0.4 * base[a] for a in "xz"), (got, base)


def test_online_backprop_does_not_depend_on_how_nets_are_grouped(monkeypatch):
    import calibrationless.train.online as train

    X, Y = _synthetic(n=25)
    whole = train_online_backprop(X, Y, 4, runs=3, seed=2, epochs=3)
    monkeypatch.setattr(train, "_CHUNK_UNITS", 5)  # one or two nets per engine call
    parts = train_online_backprop(X, Y, 4, runs=3, seed=2, epochs=3)
    # other groupings give BLAS other shapes (and summation orders): equal to a few ulp, not bit for bit
    for a, b in zip(whole, parts, strict=True):
        for wa, wb in zip(a.weights + a.biases, b.weights + b.biases, strict=True):
            assert_close_across_kernels(wb, wa)


def test_bootstrap_members_differ_and_repeat_for_a_seed():
    f, t = _toy_dataset(n=60)
    rec = dataclasses.replace(RECIPES["mlp-adam"], ensemble=2, bootstrap=True, per_axis=True, hidden=(8,))
    a = fit(rec, f, t, AUTHORS_SCRIPT, seed=3, epochs=30)[0]
    b = fit(rec, f, t, AUTHORS_SCRIPT, seed=3, epochs=30)[0]
    assert [[h.axes for h in m] for m in a.members] == [[(0,), (1,), (2,)]] * 2
    for ma, mb in zip(a.members, b.members, strict=True):
        for ha, hb in zip(ma, mb, strict=True):
            np.testing.assert_array_equal(ha.weights[0], hb.weights[0])
    spread = predict(a, f)[1]
    assert np.all(spread > 0)
