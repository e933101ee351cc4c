"""Online learning's bounded updates and its consolidation: each continued update trains on at most
``batch_rows`` samples (the newest reference point's and a draw of the earlier ones), the collection's
end consolidates on every sample, and a joint held still in the first samples is learnt from once it moves."""

from __future__ import annotations

import numpy as np
from runtime_fixtures import SCALING, replay_collection, synthetic_dataset

from calibrationless.online import OnlineLearner, OnlineUpdate, update_times_ms
from calibrationless.runtime import Localiser
from calibrationless.train import fit


def test_rehearsal_keeps_the_newest_samples_and_draws_the_rest_up_to_the_budget():
    learner = OnlineLearner("mlp-adam", SCALING, None, batch_rows=50)
    try:
        rows = learner.rehearsal_rows(400, 12, update=3)
        assert rows.size == 50 and np.unique(rows).size == 50
        assert set(range(388, 400)) <= set(rows.tolist())  # the new reference point, whole
        assert np.all(rows < 400) and np.sum(rows < 388) == 38
        again = learner.rehearsal_rows(400, 12, update=3)
        assert np.array_equal(rows, again)  # seeded by the update's number
        assert not np.array_equal(rows, learner.rehearsal_rows(400, 12, update=4))
        assert np.array_equal(learner.rehearsal_rows(40, 12, update=3), np.arange(40))  # under the budget: all
    finally:
        learner.close(final_update=False)


def test_updates_are_bounded_and_the_collection_ends_with_a_consolidation_on_every_sample():
    ds = synthetic_dataset(n=160, n_rp=16)
    held = np.isin(ds.rp_id, [0, 1])
    learner = OnlineLearner("mlp-adam", SCALING, None, heldout=(ds.features[held], ds.targets_m[held]),
                            first_steps=20, steps=3, min_rps=2, batch_rows=40, final_steps=30)
    replay_collection(learner, ds, range(2, 16))
    learner.close(final_update=True)
    assert not learner.errors
    hist = learner.history
    kinds = [u.kind for u in hist]
    assert kinds[0] == "first" and kinds[-1] == "consolidation" and set(kinds[1:-1]) == {"update"}
    updates = [u for u in hist if u.kind == "update"]
    assert all(u.rows == min(40, u.n_samples) and u.steps == 3 for u in updates)
    assert max(u.n_samples for u in updates) > 40  # the budget did cut
    last = hist[-1]
    assert last.steps == 30 and last.rows == last.n_samples == int((~held).sum())
    assert learner.model.meta["n_train"] == last.n_samples  # consolidated on every sample
    times = update_times_ms(hist)
    assert times["consolidation"] == last.update_ms and times["cpu_p95"] >= times["cpu_median"] > 0
    assert all(np.isfinite(u.cpu_ms) for u in hist)


def test_update_times_leave_the_first_model_and_the_consolidation_out():
    hist = [OnlineUpdate(10, 3, None, 900.0, 300, "first"), OnlineUpdate(20, 4, None, 10.0, 5, "update", 20, 9.0),
            OnlineUpdate(30, 5, None, 30.0, 5, "update", 30, 20.0), OnlineUpdate(30, 5, None, 700.0, 75,
                                                                               "consolidation", 30, 690.0)]
    t = update_times_ms(hist)
    assert t["median"] == 20.0 and t["first"] == 900.0 and t["consolidation"] == 700.0
    assert t["cpu_median"] == 14.5


def test_a_joint_still_in_the_first_samples_is_learnt_from_once_it_moves():
    ds = synthetic_dataset(n=120, n_rp=12)
    f = ds.features.copy()
    j = 12  # the neck pitch: still while the first model is trained
    still = f.copy()
    still[:, j] = still[0, j]
    (first,) = fit("stereo-ensemble", still, ds.targets_m, SCALING, seed=0, epochs=5)
    assert all(np.all(h.weights[0][j] == 0.0) for m in first.members for h in m)
    (cont,) = fit("stereo-ensemble", f, ds.targets_m, SCALING, seed=0, epochs=5, init_model=first, lr=1e-3)
    assert any(np.any(h.weights[0][j] != 0.0) for m in cont.members for h in m)
    assert np.all(np.isfinite(Localiser.from_model(cont).predict(f)))
