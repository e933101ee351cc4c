"""The faster collection path gives what the old one gave: the guard's watch reusing a still robot's
capsules reports the same distances, and a fixed-seed collection stores the same detections (within
0.1 px) and labels (within 0.01 mm) either way."""

from __future__ import annotations

import numpy as np

from calibrationless.dataset import load_folder
from controller.collect import CollectConfig, CollectionDevices, Collector
from controller.safety import DEFAULT_SAFE_POSES, CollisionGuard
from drivers import description as kin
from drivers.description import CollisionModel
from drivers.workcell import open_workcell
from tools.collect_rp import measured_placer_base


def test_the_watch_reusing_a_still_robot_reports_what_a_fresh_computation_does():
    model = CollisionModel.from_layout(kin.NOMINAL_LAYOUT)
    fast = CollisionGuard(model, margin_m=0.03)
    slow = CollisionGuard(model, margin_m=0.03)
    slow.reuse_unchanged_robot = False
    rng = np.random.default_rng(3)
    h = {n: float(DEFAULT_SAFE_POSES.humanoid_deg[n]) for n in kin.HUMANOID_JOINT_NAMES
         if n in DEFAULT_SAFE_POSES.humanoid_deg}
    p = dict(DEFAULT_SAFE_POSES.placer_deg)
    for step in range(40):
        # the humanoid moves while the placer holds, then the other way round, then both
        if step < 15 or step >= 30:
            h = {n: v + float(rng.normal(0, 2.0)) for n, v in h.items()}
        if step >= 15:
            p = {n: v + float(rng.normal(0, 2.0)) for n, v in p.items()}
        a, b = fast.watch(h, p), slow.watch(h, p)
        assert a.status == b.status and a.min_pair == b.min_pair and a.pair == b.pair
        np.testing.assert_allclose(a.distance_m, b.distance_m, rtol=0, atol=1e-12)
        np.testing.assert_allclose(fast._watch_distances(h, p), slow.distances(h, p)[0], rtol=0, atol=1e-12)


def _collect(tmp_path, reuse: bool):
    wc = open_workcell("sim", sim_options={"seed": 6, "renderer": "auto"})
    old = CollisionGuard.reuse_unchanged_robot
    try:
        wc.activate()
        wc.root_T_placer_base = measured_placer_base(wc)[0]
        CollisionGuard.reuse_unchanged_robot = reuse
        out = tmp_path / f"reuse{int(reuse)}"
        Collector(CollectionDevices.from_workcell(wc), CollectConfig(samples=4, rps=1, seed=9), out).run()
        return load_folder(out)
    finally:
        CollisionGuard.reuse_unchanged_robot = old
        wc.close()


def test_a_fixed_seed_collection_stores_the_same_detections_and_labels_on_both_paths(tmp_path):
    new, old = _collect(tmp_path, True), _collect(tmp_path, False)
    assert len(new) == len(old) == 4
    np.testing.assert_array_equal(new.rp_id, old.rp_id)
    np.testing.assert_array_equal(new.diagnostics["pose_attempt"], old.diagnostics["pose_attempt"])
    np.testing.assert_allclose(new.features[:, :12], old.features[:, :12], rtol=0, atol=0.1)  # px
    np.testing.assert_allclose(new.features[:, 12:], old.features[:, 12:], rtol=0, atol=1e-6)  # deg
    np.testing.assert_allclose(new.targets_m, old.targets_m, rtol=0, atol=1e-5)  # 0.01 mm
