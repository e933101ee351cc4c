"""A collection that keeps its images: a crash between a sample's images and its row, then a resume,
leaves images and rows consistent; reprocessing the images gives the collected features; and the
observer sees the collection's events."""

from __future__ import annotations

import numpy as np
import pytest

from calibrationless.dataset import load_folder
from calibrationless.dataset.format import DatasetWriter
from calibrationless.dataset.images import ImageCodec, ImageStore
from calibrationless.dataset.reprocess import reprocess
from controller.collect import CollectConfig, CollectionDevices, Collector
from controller.observe import Observer
from drivers.workcell import open_workcell
from tools.collect_rp import measured_placer_base


class _Crash(Exception):
    pass


class _Recorder(Observer):
    def __init__(self) -> None:
        self.events: dict[str, int] = {}
        self.guard_seen = False

    def _count(self, name: str) -> None:
        self.events[name] = self.events.get(name, 0) + 1

    def on_move(self, t_s, moves) -> None:
        self._count("move")
        assert len(moves) == 2

    def on_tick(self, t_s, humanoid_deg, placer_deg, guard) -> None:
        self._count("tick")
        assert "neck_pitch" in humanoid_deg
        self.guard_seen |= guard is not None and guard.min_pair is not None and guard.distance_m > 0

    def on_stereo(self, t_s, images_bgr, detections) -> None:
        self._count("stereo")
        assert images_bgr["left"].shape == (480, 640, 3) and set(detections) == {"left", "right"}

    def on_sample(self, t_s, sample) -> None:
        self._count("sample")


@pytest.fixture(scope="module")
def wc():
    w = open_workcell("sim", sim_options={"seed": 4, "renderer": "auto"})
    w.activate()
    w.root_T_placer_base = measured_placer_base(w)[0]
    try:
        yield w
    finally:
        w.close()


def test_crash_after_the_images_then_resume_keeps_images_and_rows_consistent(wc, tmp_path, monkeypatch):
    out = tmp_path / "ds"
    devices = CollectionDevices.from_workcell(wc)
    original = DatasetWriter.append
    calls = [0]

    def crashing_append(self, row, sample_id=None):
        calls[0] += 1
        if calls[0] == 3:
            raise _Crash  # the third sample's images are stored, its row is not
        return original(self, row, sample_id)

    monkeypatch.setattr(DatasetWriter, "append", crashing_append)
    rec = _Recorder()
    with pytest.raises(_Crash):
        Collector(devices, CollectConfig(samples=5, rps=1, seed=2), out, keep_images=ImageCodec(),
                  observer=rec).run()
    assert ImageStore(out).sample_ids() == [0, 1, 2]  # sample 2's images, no row yet
    monkeypatch.setattr(DatasetWriter, "append", original)
    rep = Collector(devices, None, out, resume=True).run()  # the store is resumed without being asked
    assert rep.complete
    ds = load_folder(out)
    store = ImageStore(out)
    assert store.sample_ids() == sorted(ds.sample_id.tolist()) == list(range(5))
    # the observer saw moves, watched ticks with the guard's closest pair, pairs and samples
    assert rec.events["sample"] == 2 and rec.events["stereo"] >= 3 and rec.events["tick"] > 10
    assert rec.events["move"] >= 3 and rec.guard_seen

    # the same detector on the stored images gives the collected features (the default codec keeps
    # the object's region losslessly)
    rep2 = reprocess(out, tmp_path / "again", "red-block", progress=False)
    again = load_folder(tmp_path / "again")
    assert rep2.samples_out == 5 and rep2.max_feature_change_px <= 0.1
    np.testing.assert_allclose(again.features, ds.features, atol=0.1)
    np.testing.assert_allclose(again.targets_m, ds.targets_m, atol=1e-5)
