"""The rerun logger: the entities a collection logs (through a fake stream), a real .rrd file, and
``dataset-view`` on a dataset with images. No viewer process is started."""

from __future__ import annotations

import ast
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rerun")

from controller.collect import CollectConfig, CollectionDevices, Collector  # noqa: E402
from drivers.description import CollisionModel  # noqa: E402
from drivers.workcell import open_workcell  # noqa: E402
from tools.collect_rp import measured_placer_base  # noqa: E402
from viewer.rerun_logger import RerunLogger  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]


class FakeStream:
    """What a ``rerun.RecordingStream`` is given: (time, entity path, archetype) per call."""

    def __init__(self) -> None:
        self.t = None
        self.logged: list[tuple[float | None, str, object]] = []

    def set_time(self, timeline, duration=None, sequence=None, **_):
        assert timeline in ("clock", "sample")
        self.t = duration if duration is not None else sequence

    def log(self, path, archetype, static=False):
        self.logged.append((None if static else self.t, path, archetype))

    def paths(self) -> set[str]:
        return {p for _, p, _ in self.logged}

    def of(self, path: str) -> list:
        return [a for _, p, a in self.logged if p == path]


@pytest.fixture(scope="module")
def logged(tmp_path_factory):
    wc = open_workcell("sim", sim_options={"seed": 3, "renderer": "auto"})
    try:
        wc.activate()
        wc.root_T_placer_base = measured_placer_base(wc)[0]
        devices = CollectionDevices.from_workcell(wc)
        stream = FakeStream()
        logger = RerunLogger(stream, model=CollisionModel.for_profile(devices),
                             sim_truth=wc.host.ground_truth.block_position_root)
        out = tmp_path_factory.mktemp("viewer") / "ds"
        collector = Collector(devices, CollectConfig(samples=3, rps=1, seed=4), out, observer=logger)
        logger.set_fixed_humanoid(collector.fixed_deg)
        collector.run()
        logger.on_reject(1.0, "stereo_skew")
        logger.on_fault(2.0, "can0: bus off")
        logger.on_estimate(3.0, np.array([-0.3, 0.1, 0.05]), np.array([0.002, 0.003, 0.004]),
                           {"left": (320.0, 240.0)})
        yield stream
    finally:
        wc.close()


def test_a_collection_logs_robots_cameras_guard_labels_and_events(logged):
    paths = logged.paths()
    for p in ("world", "world/model/capsules", "world/model/table", "world/plan/block", "world/plan/head",
              "cameras/left/image", "cameras/right/image", "cameras/left/detection", "guard/clearance_m",
              "world/label", "world/sim_truth/block", "events", "world/estimate", "world/estimate/spread",
              "cameras/left/estimate"):
        assert p in paths, p
    times = [t for t, _, _ in logged.logged if t is not None]
    # one clock timeline, advancing (frames carry their own, slightly earlier, timestamps)
    assert min(times) >= 0 and max(times) > min(times) + 1.0
    clearance = [t for t, p, _ in logged.logged if p == "guard/clearance_m"]
    assert clearance == sorted(clearance) and len(clearance) > 10
    labels = logged.of("world/label")
    assert len(labels) == 3  # one update per stored sample
    texts = [str(a.text.as_arrow_array()[0]) for a in logged.of("events") if hasattr(a, "text")]
    assert any("rejected: stereo_skew" in t for t in texts) and any("bus off" in t for t in texts)
    assert sum("sample stored" in t for t in texts) == 3


def test_recording_to_a_file_writes_an_rrd(tmp_path):
    path = tmp_path / "run.rrd"
    logger = RerunLogger.recording(path, application="test")
    logger.on_reject(0.5, "camera_timeout")
    logger.on_estimate(1.0, np.zeros(3), None)
    logger.close()
    data = path.read_bytes()
    # the SDK has no reader in Python (the entities are checked through the fake stream above): a
    # whole rrd file, header to footer, that grows with what is logged
    assert data[:4] == b"RRF2" and data.endswith(b"RRF2FOOT\x01\x00\x00\x00")
    sizes = []
    for n in (1, 200):
        logger = RerunLogger.recording(tmp_path / f"{n}.rrd", application="test")
        for i in range(n):
            logger.on_reject(0.5 + i, f"camera_timeout {i}")
        logger.close()
        sizes.append((tmp_path / f"{n}.rrd").stat().st_size)
    assert sizes[1] > sizes[0]


def test_the_controller_never_imports_the_viewer():
    for py in (ROOT / "controller").glob("*.py"):
        tree = ast.parse(py.read_text())
        for node in ast.walk(tree):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else (
                [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
            assert not any(n.split(".")[0] in ("rerun", "viewer") for n in names), py


def _small_dataset(folder: Path, n: int = 4) -> None:
    from calibrationless.dataset.format import DatasetWriter
    from calibrationless.dataset.images import ImageCodec, ImageStoreWriter
    from calibrationless.features import FEATURE_NAMES, TARGET_NAMES

    rng = np.random.default_rng(0)
    with DatasetWriter.create(folder, {"kind": "test"}) as w, ImageStoreWriter.create(folder, ImageCodec("png")) as st:
        for i in range(n):
            img = rng.integers(0, 255, (48, 64, 3), dtype=np.uint8)
            st.append(w.next_sample_id, {"left": img, "right": img})
            row = {"rp_id": i, "t_s": float(i), "reachable": None}
            row.update(zip(FEATURE_NAMES, [10.0, 12.0, 5.0, 6.0, 10.0, 12.0] * 2 + [0.0] * 9, strict=True))
            row.update(zip(TARGET_NAMES, (-0.3, 0.01 * i, 0.05), strict=True))
            w.append(row)


def test_dataset_view_colours_by_error_and_shows_the_images(tmp_path):
    from calibrationless.dataset import load_folder
    from calibrationless.dataset.images import ImageStore
    from tools.dataset_view import error_colors, log_dataset, main

    folder = tmp_path / "ds"
    _small_dataset(folder)
    ds = load_folder(folder)
    est = ds.targets_m + np.array([[0.0, 0.0, 0.001], [0.0, 0.0, 0.002], [0.0, 0.0, 0.004], [0.0, 0.0, 0.05]])
    stream = FakeStream()
    counts = log_dataset(stream, ds, est, ImageStore(folder), max_images=10)
    assert counts == {"samples": 4, "images": 4}
    assert {"world/targets", "world/estimates", "cameras/left/image", "cameras/right/detection",
            "error_mm"} <= stream.paths()
    c = error_colors(np.linalg.norm(est - ds.targets_m, axis=1))
    assert c[3, 0] > c[0, 0] and c[3, 2] < c[0, 2]  # the worst sample is the reddest
    assert main([str(folder), "--rrd", str(tmp_path / "v.rrd")]) == 0
    assert (tmp_path / "v.rrd").stat().st_size > 1000
    assert main([str(folder)]) == 2  # neither --viewer nor --rrd


@pytest.mark.parametrize("argv, needle", [
    (["--rrd", "/nonexistent-folder/run.rrd"], "folder /nonexistent-folder does not exist"),
    (["--keep-images", "--image-quality", "0"], "quality must be an integer 1..100"),
])
def test_collect_rp_refuses_bad_viewer_and_image_options_in_one_line(tmp_path, capsys, argv, needle):
    from tools.collect_rp import main

    code = main(["--devices", "sim", "--samples", "2", "--out", str(tmp_path / "ds"), *argv])
    err = capsys.readouterr().err
    assert code == 2 and needle in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "ds").exists()


def test_viewer_without_a_display_is_refused(tmp_path, capsys, monkeypatch):
    from tools.collect_rp import main

    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert main(["--devices", "sim", "--samples", "2", "--out", str(tmp_path / "ds"), "--viewer"]) == 2
    assert "--viewer needs a display" in capsys.readouterr().err
