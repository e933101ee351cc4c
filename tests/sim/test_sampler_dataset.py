"""The direct sampler: poses that look at the block, reference points, and the dataset it writes."""

from __future__ import annotations

import json

import numpy as np
import pytest

from calibrationless.dataset import load_folder
from calibrationless.features import FEATURE_NAMES, JOINT_NAMES, ScalingLimits
from drivers import description as kin
from drivers.description.gaze import eye_normalised as target_in_eyes
from drivers.description.gaze import look_at
from sim_devices.instance import RobotInstance
from tools.sampling import (
    ENCODER_TICKS_PER_DEG,
    INSTANCE_FILE,
    SIM_SCALING,
    TRUTH_FILE,
    PoseSampler,
    PoseSpec,
    SamplerConfig,
    SamplerError,
    draw_reference_points,
    quantise_encoders,
    run_sampler,
)

INSTANCE = RobotInstance.sample(17)
LAYOUT = INSTANCE.layout
LO = np.asarray(LAYOUT.block_workspace_min_m)
HI = np.asarray(LAYOUT.block_workspace_max_m)


@pytest.fixture(scope="module")
def small_dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("sim") / "ds"
    report = run_sampler(SamplerConfig(samples=20, rps=4, seed=5), INSTANCE, out, progress=False)
    return out, report


def test_small_run_writes_a_valid_dataset(small_dataset) -> None:
    out, report = small_dataset
    ds = load_folder(out)
    assert len(ds) == 20 and report.samples == 20
    assert ds.n_reference_points == 4
    assert np.all(np.isfinite(ds.features)) and np.all(np.isfinite(ds.targets_m))
    meta = ds.meta
    assert meta["renderer"] == report.renderer == "tiny"
    assert meta["robot_instance"] == {"file": INSTANCE_FILE, "seed": INSTANCE.seed}
    assert meta["label_frame"] == "root" and meta["registration"]["method"] == "profile"
    np.testing.assert_allclose(meta["registration"]["root_T_placer_base"], INSTANCE.nominal_placer_base())
    assert RobotInstance.load(out / INSTANCE_FILE) == INSTANCE
    assert meta["seed"] == 5 and meta["instance_seed"] == 17
    assert set(meta["rejections"]) == {"not_found", "truncated"}
    assert meta["attempts"] == 20 + sum(meta["rejections"].values())
    scaling = ScalingLimits.from_dict(meta["scaling"])
    assert scaling == SIM_SCALING
    assert not scaling.extrapolation_mask(ds.features).any()
    for name in ("left_area_px", "right_area_px", "attempts"):
        assert name in ds.diagnostics


def test_targets_are_the_placers_labels_not_the_truth(small_dataset) -> None:
    out, _ = small_dataset
    ds = load_folder(out)
    rps = np.asarray(ds.meta["reference_points_root_m"])
    for rp in np.unique(ds.rp_id):
        t = ds.targets_m[ds.rp_id == rp]
        assert np.ptp(t, axis=0).max() == 0.0  # one position per reference point
        np.testing.assert_allclose(t[0], rps[rp], atol=1e-9)  # the nominal placer's label is the planned RP
        assert np.all(t[0] >= LO) and np.all(t[0] <= HI)
    # the label in the placer's frame, through the recorded registration, is the root-frame label
    reg = np.asarray(ds.meta["registration"]["root_T_placer_base"])
    p = ds.targets_in("placer")
    np.testing.assert_allclose(p @ reg[:3, :3].T + reg[:3, 3], ds.targets_m, atol=1e-9)
    motors = [{n: ds.diagnostics[f"{n}_deg"][i] for n in kin.KATANA_MOTOR_NAMES} for i in range(len(ds))]
    fk = np.array([kin.katana_block_pose(kin.NOMINAL_KATANA, m)[:3, 3] for m in motors])
    np.testing.assert_allclose(fk, p, atol=1e-9)  # from the encoders, through the nominal model
    # and the truth (written for scoring only) is off by the instance's base, placer and seating errors
    truth = np.loadtxt(out / TRUTH_FILE, delimiter=",", skiprows=1)
    err_mm = 1e3 * np.linalg.norm(truth - ds.targets_m, axis=1)
    assert truth.shape == ds.targets_m.shape
    assert 0.5 < np.median(err_mm) and err_mm.max() < 20.0


def test_features_look_like_detections_and_encoders(small_dataset) -> None:
    ds = load_folder(small_dataset[0])
    f = ds.features
    col = {n: i for i, n in enumerate(FEATURE_NAMES)}
    for eye in ("left", "right"):
        cx, x, w = f[:, col[f"{eye}_cx_px"]], f[:, col[f"{eye}_x_px"]], f[:, col[f"{eye}_w_px"]]
        assert np.all((x > 0) & (x + w < 640) & (cx > x) & (cx < x + w))
    joints = f[:, 12:]
    ticks = joints * ENCODER_TICKS_PER_DEG
    np.testing.assert_allclose(ticks, np.round(ticks), atol=1e-6)  # whole encoder ticks
    for k, name in enumerate(JOINT_NAMES):
        lo, hi = kin.HUMANOID_JOINT_LIMITS_DEG[name]
        assert np.all(joints[:, k] >= lo - 0.01) and np.all(joints[:, k] <= hi + 0.01)
    # poses vary: the torso and the gaze differ from sample to sample
    assert np.std(joints[:, JOINT_NAMES.index("torso_yaw")]) > 3.0
    assert np.std(joints[:, JOINT_NAMES.index("eyes_version")]) > 1.0


def test_same_seed_same_dataset_other_seed_other_dataset(tmp_path) -> None:
    cfg = SamplerConfig(samples=6, rps=2, seed=9)
    run_sampler(cfg, INSTANCE, tmp_path / "a", progress=False)
    run_sampler(cfg, INSTANCE, tmp_path / "b", progress=False)
    run_sampler(SamplerConfig(samples=6, rps=2, seed=10), INSTANCE, tmp_path / "c", progress=False)
    # byte identity holds within one machine and process (the same kernels run the same calls); across
    # machines the numbers agree only to a few ulp, which the README says
    a = (tmp_path / "a" / "samples.csv").read_bytes()
    assert a == (tmp_path / "b" / "samples.csv").read_bytes()
    assert a != (tmp_path / "c" / "samples.csv").read_bytes()
    ma = json.loads((tmp_path / "a" / "meta.json").read_text())
    mb = json.loads((tmp_path / "b" / "meta.json").read_text())
    ma.pop("render_ms_mean")
    mb.pop("render_ms_mean")
    assert ma == mb


def test_rejections_are_counted_and_the_count_is_still_reached(tmp_path) -> None:
    # A fixation point far from the block puts it at or beyond the image border in many poses.
    cfg = SamplerConfig(samples=3, rps=1, seed=2, pose=PoseSpec(fixation_jitter_m=0.15))
    report = run_sampler(cfg, INSTANCE, tmp_path / "r", progress=False)
    assert len(load_folder(tmp_path / "r")) == 3
    assert sum(report.rejections.values()) > 0
    assert report.attempts == 3 + sum(report.rejections.values())
    assert sum(report.rejections_by_eye.values()) >= sum(report.rejections.values())


def test_explicit_reference_points(tmp_path) -> None:
    pts = ((-0.40, -0.10, 0.05), (-0.30, 0.05, 0.15))
    run_sampler(SamplerConfig(samples=2, rps=2, seed=1, reference_points_m=pts), INSTANCE, tmp_path / "e",
                progress=False)
    ds = load_folder(tmp_path / "e")
    np.testing.assert_allclose(ds.targets_m, np.asarray(pts), atol=1e-9)


# --- parts that need no rendering -----------------------------------------------------------------


def test_look_at_centres_the_point_in_both_nominal_eyes() -> None:
    geom = kin.NOMINAL_HUMANOID
    for p, share in (((-0.35, -0.05, 0.10), 1.0), ((-0.45, 0.10, 0.0), 0.5), ((-0.30, -0.20, 0.18), 0.7)):
        j = look_at(geom, {"torso_pitch": 10.0, "torso_yaw": 5.0}, np.asarray(p), neck_share=share)
        kin.check_joint_limits(j)
        assert np.abs(target_in_eyes(geom, j, np.asarray(p))).max() < 2e-3  # about 1 px
        assert j["eyes_vergence"] > 5.0  # the eyes converge on a near point


def test_pose_sampler_stays_within_limits() -> None:
    ps = PoseSampler(PoseSpec(), np.random.default_rng(0))
    for _ in range(30):
        q = ps.sample(np.random.default_rng(1).uniform(LO, HI))
        kin.check_joint_limits(q)
        assert 0.0 <= q["torso_pitch"] <= 30.0 and q["neck_roll"] == 0.0


def test_quantise_encoders() -> None:
    rng = np.random.default_rng(0)
    q = quantise_encoders({"neck_pitch": -12.34567, "eyes_version": 3.0}, rng, noise_ticks=0.0)
    assert q["neck_pitch"] * ENCODER_TICKS_PER_DEG == pytest.approx(round(-12.34567 * ENCODER_TICKS_PER_DEG))
    assert abs(q["neck_pitch"] + 12.34567) <= 0.5 / ENCODER_TICKS_PER_DEG + 1e-12
    noisy = [quantise_encoders({"eyes_tilt": 1.0}, rng, 1.0)["eyes_tilt"] for _ in range(200)]
    assert 0.2 / ENCODER_TICKS_PER_DEG < np.std(noisy) < 3.0 / ENCODER_TICKS_PER_DEG


def test_coverage_placement_spreads_the_points() -> None:
    def min_gap(pts: np.ndarray) -> float:
        d = np.linalg.norm(pts[:, None] - pts[None], axis=2)
        return float(d[np.triu_indices(len(pts), 1)].min())

    cov = draw_reference_points(30, LO, HI, np.random.default_rng(0), INSTANCE, "coverage")
    rnd = draw_reference_points(30, LO, HI, np.random.default_rng(0), INSTANCE, "random")
    assert cov.shape == rnd.shape == (30, 3)
    assert np.all(cov >= LO) and np.all(cov <= HI)
    assert min_gap(cov) > 2 * min_gap(rnd)


@pytest.mark.parametrize(
    "config, message",
    [
        (SamplerConfig(samples=0, rps=1), "samples"),
        (SamplerConfig(samples=5, rps=6), "rps"),
        (SamplerConfig(samples=5, rps=1, pose=PoseSpec(torso_pitch_deg=(-30.0, 10.0))), "torso_pitch"),
        (SamplerConfig(samples=5, rps=1, pose=PoseSpec(neck_roll_deg=(5.0, -5.0))), "neck_roll"),
        (SamplerConfig(samples=5, rps=1, pose=PoseSpec(arm_deg={"l_elbow": 150.0})), "l_elbow"),
        (SamplerConfig(samples=5, rps=1, workspace_min_m=(-0.9, -0.3, 0.0), workspace_max_m=(-0.3, 0.1, 0.2)),
         "workspace"),
        (SamplerConfig(samples=5, rps=1, reference_points_m=((-0.35, -0.05, 0.5),)), "outside the workspace"),
        (SamplerConfig(samples=5, rps=2, reference_points_m=((-0.35, -0.05, 0.1),)), "reference points given"),
        (SamplerConfig(samples=5, rps=1, renderer="vulkan"), "renderer"),
    ],
)
def test_bad_input_is_refused_with_a_clear_message(config, message, tmp_path) -> None:
    with pytest.raises(SamplerError, match=message):
        run_sampler(config, INSTANCE, tmp_path / "x", progress=False)
    assert not (tmp_path / "x").exists()
