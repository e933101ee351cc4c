"""The direct sampler: stereo detections, encoder readings and ground truth straight from the world.

For fast learning experiments and benchmarks. It bypasses the device buses (the collection through
the drivers is ``controller.collect``): for every sample it teleports the true robot into a pose,
places the block at a reference point with the placer, renders both eyes with the true cameras,
runs the detector and reads the joints the way encoders do (quantised to 2^16/360 ticks per
degree, with a little noise). The target is what a real collection stores: the placer's encoder
angles through the NOMINAL Katana kinematics, in the placer's own frame (``placer_x_m`` ...) and in
the humanoid's root frame through a registration (``root_T_placer_base`` and its method, recorded in
``meta.json``; default the nominal layout's base, i.e. the profile's measured ``[placer_base]``).
The placer is commanded the same way (nominal inverse kinematics through the registration), so the
block sits where the true robot puts it, not where the label says. The world's true block centre is
written to ``truth.csv`` beside the dataset for scoring only (nothing here reads it back).

Poses are random but look at the workspace, like a robot that fixates what it is shown: the torso
is drawn within a range; a fixation point is drawn around the block; the neck takes a random share
of the gaze shift towards it and the eyes (tilt, version, vergence) do the rest. The gaze is solved
with the NOMINAL kinematics (that is what a gaze controller has), so on a true robot the block
lands near, not at, the image centre. Samples whose block is not found or touches the image border
in either eye are rejected and counted by reason; the pose is redrawn.

Everything is drawn from one seed, so the same seed, instance and renderer give the same dataset.
"""

from __future__ import annotations

import importlib.metadata
import logging
import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from calibrationless.dataset import DatasetWriter
from calibrationless.dataset.format import PLACER_TARGET_COLUMNS
from calibrationless.features import (
    FEATURE_NAMES,
    IMAGE_HEIGHT_PX,
    IMAGE_WIDTH_PX,
    JOINT_NAMES,
    TARGET_NAMES,
    ScalingLimits,
    feature_vector,
)
from calibrationless.vision import Detection, DetectionStatus, Detector, RedBlockDetector
from drivers import kinematics as kin
from sim_devices.instance import RobotInstance
from sim_devices.render import RenderError, StereoRenderer
from sim_devices.world import WorkspaceError, World

log = logging.getLogger(__name__)

ENCODER_TICKS_PER_DEG = 2**16 / 360.0  # 182.044: every head and torso joint of a current iCub

# Left arm out of the way: hanging beside the torso, inside the real limits.
ARM_REST_DEG: dict[str, float] = {
    "l_shoulder_pitch": 0.0,
    "l_shoulder_roll": 15.0,
    "l_shoulder_yaw": 0.0,
    "l_elbow": 20.0,
    "l_wrist_prosup": 0.0,
    "l_wrist_pitch": 0.0,
    "l_wrist_yaw": 0.0,
}

INSTANCE_FILE = "robot_instance.json"  # the true robot, saved beside samples.csv (for oracles)
TRUTH_FILE = "truth.csv"  # the true block centre (root frame) of every row, for scoring only
PLACER_TARGET_NAMES: tuple[str, ...] = PLACER_TARGET_COLUMNS
PLACER_MOTOR_COLUMNS: tuple[str, ...] = tuple(f"{n}_deg" for n in kin.KATANA_MOTOR_NAMES)  # encoder readings
LABEL_SOURCE = "placer motor encoders through the nominal Katana kinematics"
_TARGET_MARGIN_M = 0.05  # target scaling limits: the workspace box plus this on every side


class SamplerError(ValueError):
    """Bad sampler input (a range outside the joint limits, a block outside the workspace, ...)."""


def sim_scaling(
    workspace_min_m: Sequence[float] = kin.NOMINAL_LAYOUT.block_workspace_min_m,
    workspace_max_m: Sequence[float] = kin.NOMINAL_LAYOUT.block_workspace_max_m,
    name: str = "sim",
) -> ScalingLimits:
    """Scaling limits for simulated data: the image size, the real robot's joint limits, and the
    reference-point workspace plus a margin (fixed limits, as the paper's Table I)."""
    img_max = (IMAGE_WIDTH_PX, IMAGE_HEIGHT_PX) * 3
    lim = kin.HUMANOID_JOINT_LIMITS_DEG
    return ScalingLimits(
        name=name,
        feature_min=(0.0,) * 12 + tuple(lim[j][0] for j in JOINT_NAMES),
        feature_max=tuple(float(v) for v in img_max * 2) + tuple(lim[j][1] for j in JOINT_NAMES),
        target_min_m=tuple(float(v) - _TARGET_MARGIN_M for v in workspace_min_m),  # type: ignore[arg-type]
        target_max_m=tuple(float(v) + _TARGET_MARGIN_M for v in workspace_max_m),  # type: ignore[arg-type]
    )


SIM_SCALING = sim_scaling()


# --------------------------------------------------------------------------------------------------
# configuration


@dataclass(frozen=True)
class PoseSpec:
    """How the humanoid's poses are drawn (degrees; ranges are uniform ``(lo, hi)``)."""

    torso_pitch_deg: tuple[float, float] = (0.0, 30.0)
    torso_roll_deg: tuple[float, float] = (-10.0, 10.0)
    torso_yaw_deg: tuple[float, float] = (-20.0, 20.0)
    neck_roll_deg: tuple[float, float] = (0.0, 0.0)
    neck_share: tuple[float, float] = (0.4, 1.0)  # share of the gaze shift the neck takes
    neck_jitter_deg: float = 2.0  # normal noise on the neck's share
    fixation_jitter_m: float = 0.03  # normal noise (per axis) of the fixation point around the block
    arm_deg: Mapping[str, float] = field(default_factory=lambda: dict(ARM_REST_DEG))

    def ranges(self) -> dict[str, tuple[float, float]]:
        return {
            "torso_pitch": self.torso_pitch_deg,
            "torso_roll": self.torso_roll_deg,
            "torso_yaw": self.torso_yaw_deg,
            "neck_roll": self.neck_roll_deg,
        }

    def validate(self) -> None:
        lim = kin.HUMANOID_JOINT_LIMITS_DEG
        for name, (lo, hi) in self.ranges().items():
            if not (math.isfinite(lo) and math.isfinite(hi)) or lo > hi:
                raise SamplerError(f"pose range '{name}' = [{lo:g}, {hi:g}] deg is not a range (need lo <= hi)")
            jlo, jhi = lim[name]
            if lo < jlo or hi > jhi:
                raise SamplerError(
                    f"pose range '{name}' = [{lo:g}, {hi:g}] deg is outside the joint limits [{jlo:g}, {jhi:g}] deg"
                )
        lo, hi = self.neck_share
        if not 0.0 <= lo <= hi <= 1.0:
            raise SamplerError(f"neck_share = [{lo:g}, {hi:g}] must lie within [0, 1] with lo <= hi")
        if self.neck_jitter_deg < 0 or self.fixation_jitter_m < 0:
            raise SamplerError("neck_jitter_deg and fixation_jitter_m must be >= 0")
        for name in self.arm_deg:
            if name not in kin.ARM_JOINT_NAMES:
                raise SamplerError(f"arm pose: '{name}' is not a left-arm joint")
        try:
            kin.check_joint_limits(self.arm_deg)
        except kin.KinematicsError as exc:
            raise SamplerError(f"arm pose: {exc}") from None


@dataclass(frozen=True)
class SamplerConfig:
    samples: int
    rps: int
    seed: int = 0
    renderer: str = "tiny"  # "tiny", "egl" or "auto"
    pose: PoseSpec = field(default_factory=PoseSpec)
    workspace_min_m: tuple[float, float, float] | None = None  # default: the layout's block workspace
    workspace_max_m: tuple[float, float, float] | None = None
    reference_points_m: tuple[tuple[float, float, float], ...] | None = None  # explicit RPs (root frame)
    placement: str = "coverage"  # "coverage" (farthest-point) or "random"
    encoder_noise_ticks: float = 1.0  # normal noise before quantisation
    image_noise_std: float = 2.0  # renderer sensor noise (grey levels)
    max_attempts_per_sample: int = 20  # an RP that yields no sample in this many poses is replaced
    parallel: bool = False  # render the right eye in a worker process (faster on 2 cores)

    def workspace(self, layout: kin.WorkcellLayout) -> tuple[np.ndarray, np.ndarray]:
        lo = np.asarray(self.workspace_min_m if self.workspace_min_m is not None else layout.block_workspace_min_m)
        hi = np.asarray(self.workspace_max_m if self.workspace_max_m is not None else layout.block_workspace_max_m)
        return lo.astype(float), hi.astype(float)

    def validate(self, layout: kin.WorkcellLayout) -> None:
        if self.samples < 1:
            raise SamplerError(f"samples must be >= 1 (got {self.samples})")
        if self.rps < 1:
            raise SamplerError(f"rps must be >= 1 (got {self.rps})")
        if self.rps > self.samples:
            raise SamplerError(f"rps ({self.rps}) must not exceed samples ({self.samples})")
        if self.renderer not in ("tiny", "egl", "auto"):
            raise SamplerError(f"renderer must be 'tiny', 'egl' or 'auto' (got {self.renderer!r})")
        if self.placement not in ("coverage", "random"):
            raise SamplerError(f"placement must be 'coverage' or 'random' (got {self.placement!r})")
        if self.encoder_noise_ticks < 0 or self.image_noise_std < 0:
            raise SamplerError("encoder_noise_ticks and image_noise_std must be >= 0")
        if self.max_attempts_per_sample < 1:
            raise SamplerError("max_attempts_per_sample must be >= 1")
        self.pose.validate()
        lo, hi = self.workspace(layout)
        wlo, whi = np.asarray(layout.block_workspace_min_m), np.asarray(layout.block_workspace_max_m)
        if lo.shape != (3,) or hi.shape != (3,) or np.any(lo >= hi):
            raise SamplerError(f"workspace box {lo.tolist()} .. {hi.tolist()} m is empty (need min < max per axis)")
        if np.any(lo < wlo - 1e-9) or np.any(hi > whi + 1e-9):
            raise SamplerError(
                f"workspace box {lo.tolist()} .. {hi.tolist()} m leaves the block workspace "
                f"{wlo.tolist()} .. {whi.tolist()} m"
            )
        if self.reference_points_m is not None:
            if len(self.reference_points_m) != self.rps:
                raise SamplerError(f"{len(self.reference_points_m)} reference points given, rps is {self.rps}")
            for i, p in enumerate(self.reference_points_m):
                p = np.asarray(p, dtype=float)
                if p.shape != (3,) or not np.all(np.isfinite(p)):
                    raise SamplerError(f"reference point {i}: need 3 finite coordinates")
                if np.any(p < lo) or np.any(p > hi):
                    raise SamplerError(
                        f"reference point {i} at ({p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f}) m is outside the workspace "
                        f"{lo.tolist()} .. {hi.tolist()} m"
                    )

    def to_dict(self) -> dict:
        d = asdict(self)
        d["pose"]["arm_deg"] = dict(self.pose.arm_deg)
        return d


# --------------------------------------------------------------------------------------------------
# gaze: where the nominal robot must put its neck and eyes to look at a point


def target_in_eyes(geom: kin.HumanoidGeometry, joints_deg: Mapping[str, float], p_root: np.ndarray) -> np.ndarray:
    """Normalised image coordinates ``[x_l, y_l, x_r, y_r]`` (x/z, y/z) of a root point in both eyes."""
    out = np.empty(4)
    for k, eye in enumerate(("left", "right")):
        t = kin.eye_pose(geom, joints_deg, eye)
        pe = t[:3, :3].T @ (p_root - t[:3, 3])
        z = pe[2] if pe[2] > 1e-6 else 1e-6  # behind the eye: keep the residual finite and large
        out[2 * k] = pe[0] / z
        out[2 * k + 1] = pe[1] / z
    return out


# Solved angles stay this far inside the limits, so that encoder noise on a joint at its limit
# never reads outside the limits (which the fixed feature scaling would flag as extrapolation).
_LIMIT_MARGIN_DEG = 0.05


def _clamp(name: str, value_deg: float) -> float:
    lo, hi = kin.HUMANOID_JOINT_LIMITS_DEG[name]
    return float(min(max(value_deg, lo + _LIMIT_MARGIN_DEG), hi - _LIMIT_MARGIN_DEG))


def _solve(
    geom: kin.HumanoidGeometry,
    joints: dict[str, float],
    names: Sequence[str],
    residual,
    iterations: int = 8,
    h_deg: float = 0.05,
) -> dict[str, float]:
    """Gauss-Newton on ``residual(joints)`` over the named joints, clamped to the joint limits."""
    j = dict(joints)
    for _ in range(iterations):
        r = residual(j)
        jac = np.empty((r.size, len(names)))
        for c, name in enumerate(names):
            jj = dict(j)
            jj[name] += h_deg
            jac[:, c] = (residual(jj) - r) / h_deg
        step = np.linalg.lstsq(jac, -r, rcond=None)[0]
        step = np.clip(step, -20.0, 20.0)
        for c, name in enumerate(names):
            j[name] = _clamp(name, j[name] + step[c])
        if np.max(np.abs(step)) < 1e-3:
            break
    return j


def look_at(
    geom: kin.HumanoidGeometry,
    base_joints_deg: Mapping[str, float],
    fixation_root: np.ndarray,
    neck_share: float = 1.0,
    neck_jitter_deg: tuple[float, float] = (0.0, 0.0),
) -> dict[str, float]:
    """Head angles that fixate ``fixation_root`` with both eyes (from ``base_joints_deg``'s torso).

    The neck pitch and yaw first turn the head to centre the point between the eyes; the neck
    keeps ``neck_share`` of that (plus ``neck_jitter_deg`` (pitch, yaw)), and the eye tilt,
    version and vergence then centre the point in both eyes. All angles stay within the limits.
    """
    p = np.asarray(fixation_root, dtype=float).reshape(3)
    j = {n: 0.0 for n in kin.TORSO_JOINT_NAMES + kin.HEAD_JOINT_NAMES}
    j.update(base_joints_deg)
    for n in ("neck_pitch", "neck_yaw", "eyes_tilt", "eyes_version"):
        j[n] = 0.0
    head = kin.head_center_pose(geom, j)[:3, 3]
    dist = float(np.linalg.norm(p - head))
    j["eyes_vergence"] = _clamp("eyes_vergence", math.degrees(2.0 * math.atan2(0.034, max(dist, 1e-3))))

    def cyclopean(jj: dict[str, float]) -> np.ndarray:
        e = target_in_eyes(geom, jj, p)
        return np.array([0.5 * (e[0] + e[2]), 0.5 * (e[1] + e[3])])

    full = _solve(geom, j, ("neck_pitch", "neck_yaw"), cyclopean)
    for n, jit in zip(("neck_pitch", "neck_yaw"), neck_jitter_deg, strict=True):
        j[n] = _clamp(n, neck_share * full[n] + jit)
    return _solve(geom, j, ("eyes_tilt", "eyes_version", "eyes_vergence"), lambda jj: target_in_eyes(geom, jj, p))


def quantise_encoders(
    joints_deg: Mapping[str, float], rng: np.random.Generator, noise_ticks: float
) -> dict[str, float]:
    """What the encoders read: the angle plus normal noise, rounded to whole ticks (2^16/360 per deg)."""
    out = {}
    for name, v in joints_deg.items():
        ticks = v * ENCODER_TICKS_PER_DEG + (rng.normal(0.0, noise_ticks) if noise_ticks > 0 else 0.0)
        out[name] = round(ticks) / ENCODER_TICKS_PER_DEG
    return out


class PoseSampler:
    """Random humanoid poses (encoder angles, deg) that look at a given block position."""

    def __init__(self, spec: PoseSpec, rng: np.random.Generator, geom: kin.HumanoidGeometry = kin.NOMINAL_HUMANOID):
        spec.validate()
        self.spec = spec
        self.rng = rng
        self.geom = geom

    def sample(self, block_root: np.ndarray) -> dict[str, float]:
        s, rng = self.spec, self.rng
        base = {n: float(rng.uniform(lo, hi)) for n, (lo, hi) in s.ranges().items()}
        base.update(s.arm_deg)
        fixation = np.asarray(block_root, dtype=float) + rng.normal(0.0, s.fixation_jitter_m, 3)
        share = float(rng.uniform(*s.neck_share))
        jitter = (float(rng.normal(0.0, s.neck_jitter_deg)), float(rng.normal(0.0, s.neck_jitter_deg)))
        pose = look_at(self.geom, base, fixation, share, jitter)
        kin.check_joint_limits(pose)
        return pose


# --------------------------------------------------------------------------------------------------
# reference points


def default_registration(instance: RobotInstance) -> dict:
    """The profile's measured base (the nominal layout's): what a collection uses by default."""
    return {"method": "profile", "source": "profile [placer_base] (nominal layout)",
            "root_T_placer_base": instance.nominal_placer_base().tolist()}


def placer_command(root_T_base: np.ndarray, p_root: np.ndarray) -> dict[str, float]:
    """Motor angles that the NOMINAL placer model gives for a block at ``p_root`` through the
    registered base (raises ``kin.UnreachableError``)."""
    base_T_root = kin.invert_transform(np.asarray(root_T_base, dtype=float))
    p_base = base_T_root[:3, :3] @ np.asarray(p_root, dtype=float) + base_T_root[:3, 3]
    return kin.katana_ik(kin.NOMINAL_KATANA, p_base)


def placer_label(root_T_base: np.ndarray, motors_deg: Mapping[str, float]) -> tuple[np.ndarray, np.ndarray]:
    """The stored target of a placement: (placer frame, root frame) from the motor encoders."""
    p_placer = kin.katana_block_pose(kin.NOMINAL_KATANA, motors_deg)[:3, 3]
    t = np.asarray(root_T_base, dtype=float)
    return p_placer, t[:3, :3] @ p_placer + t[:3, 3]


def _reachable(root_T_base: np.ndarray, p_root: np.ndarray) -> bool:
    try:
        placer_command(root_T_base, p_root)
    except kin.UnreachableError:
        return False
    return True


def draw_reference_points(
    k: int,
    lo: np.ndarray,
    hi: np.ndarray,
    rng: np.random.Generator,
    instance: RobotInstance | np.ndarray,
    placement: str = "coverage",
    candidates_per_point: int = 16,
) -> np.ndarray:
    """``k`` reachable block positions (root frame) in the box ``lo..hi``.

    ``coverage``: greedy farthest-point selection among random reachable candidates, so the points
    spread evenly through the workspace; ``random``: uniform draws (the paper's placement). Reach is
    judged with the nominal placer through ``instance`` (a registered ``root_T_placer_base``, or an
    instance: its nominal base).
    """
    root_T_base = instance.nominal_placer_base() if isinstance(instance, RobotInstance) else np.asarray(instance)
    n_cand = k * (candidates_per_point if placement == "coverage" else 1)
    cand: list[np.ndarray] = []
    tries = 0
    while len(cand) < n_cand:
        tries += 1
        if tries > 50 * n_cand + 1000:
            raise SamplerError(f"the placer reaches too little of the workspace {lo.tolist()} .. {hi.tolist()} m")
        p = rng.uniform(lo, hi)
        if _reachable(root_T_base, p):
            cand.append(p)
    pts = np.asarray(cand)
    if placement == "random":
        return pts
    chosen = [0]
    d = np.linalg.norm(pts - pts[0], axis=1)
    for _ in range(1, k):
        i = int(np.argmax(d))
        chosen.append(i)
        d = np.minimum(d, np.linalg.norm(pts - pts[i], axis=1))
    return pts[chosen]


# --------------------------------------------------------------------------------------------------
# the sampler


@dataclass
class SamplerReport:
    folder: Path
    samples: int
    reference_points: int
    attempts: int
    rejections: dict[str, int]
    rejections_by_eye: dict[str, int]
    rps_replaced: int
    renderer: str
    render_ms_mean: float
    elapsed_s: float


def _software_version() -> str:
    try:
        return importlib.metadata.version("calibrationless")
    except importlib.metadata.PackageNotFoundError:
        return ""


def _reject_reason(left: Detection, right: Detection) -> str | None:
    if left.found and right.found:
        return None
    statuses = (left.status, right.status)
    return "not_found" if DetectionStatus.NOT_FOUND in statuses else "truncated"


def run_sampler(
    config: SamplerConfig,
    instance: RobotInstance,
    out_dir: str | Path,
    detector: Detector | None = None,
    progress: bool = True,
    registration: Mapping | None = None,
) -> SamplerReport:
    """Render ``config.samples`` samples on ``instance`` and write them as a dataset folder.

    ``registration`` (``method``, ``root_T_placer_base`` and its details) places the labels in the
    root frame; default :func:`default_registration`.
    """
    layout = instance.layout
    reg = dict(default_registration(instance) if registration is None else registration)
    try:
        root_T_base = np.asarray(reg["root_T_placer_base"], dtype=float).reshape(4, 4)
    except (KeyError, TypeError, ValueError):
        raise SamplerError("registration: need 'root_T_placer_base' as a 4x4 matrix") from None
    config.validate(layout)
    out_dir = Path(out_dir)
    csv_path = out_dir / "samples.csv"
    if csv_path.exists() and csv_path.stat().st_size > 0:
        raise SamplerError(f"{csv_path}: already holds samples (choose another output folder)")
    detector = detector or RedBlockDetector()
    root_seq = np.random.SeedSequence(int(config.seed))
    rp_seq, pose_seq, enc_seq, render_seq = root_seq.spawn(4)
    rp_rng = np.random.default_rng(rp_seq)
    enc_rng = np.random.default_rng(enc_seq)
    poses = PoseSampler(config.pose, np.random.default_rng(pose_seq))
    lo, hi = config.workspace(layout)
    if config.reference_points_m is not None:
        rps = np.asarray(config.reference_points_m, dtype=float)
        for i, p in enumerate(rps):
            if not _reachable(root_T_base, p):
                raise SamplerError(
                    f"reference point {i} at ({p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f}) m is out of the placer's reach"
                )
    else:
        rps = draw_reference_points(config.rps, lo, hi, rp_rng, root_T_base, config.placement)
    per_rp = [config.samples // config.rps + (1 if i < config.samples % config.rps else 0) for i in range(config.rps)]

    t_start = time.perf_counter()
    world = World(instance=instance)
    renderer = None
    try:
        try:
            renderer = StereoRenderer(
                world,
                renderer=config.renderer,
                noise_std=config.image_noise_std,
                seed=int(render_seq.generate_state(1)[0]),
                parallel=config.parallel,
            )
        except RenderError as exc:
            raise SamplerError(f"renderer '{config.renderer}': {exc}") from None
        default_workspace = config.workspace_min_m is None and config.workspace_max_m is None
        scaling = sim_scaling(lo, hi, name="sim" if default_workspace else "sim-custom")
        meta = {
            "source": "sim-dataset (direct sampler)",
            "software_version": _software_version(),
            "frame": "root (iCub root: x backward, y right, z up)",
            "label_frame": "root",
            "label_from": LABEL_SOURCE,
            "placer_target_columns": list(PLACER_TARGET_NAMES),
            "registration": reg,
            "units": {"image": "px", "joints": "deg", "targets": "m"},
            "scaling": scaling.to_dict(),
            "robot_instance": {"file": INSTANCE_FILE, "seed": instance.seed},
            "instance_seed": instance.seed,
            "truth_file": TRUTH_FILE,
            "seed": int(config.seed),
            "renderer": renderer.renderer,
            "sampler": config.to_dict(),
            "encoder_ticks_per_deg": ENCODER_TICKS_PER_DEG,
            "reference_points_root_m": rps.tolist(),
        }
        extra = (*PLACER_TARGET_NAMES, *PLACER_MOTOR_COLUMNS, "left_area_px", "right_area_px", "attempts")
        writer = DatasetWriter.create(out_dir, meta, extra_columns=extra)
        instance.save(out_dir / INSTANCE_FILE)
        truth_fh = (out_dir / TRUTH_FILE).open("w", encoding="utf-8")
        truth_fh.write("x_m,y_m,z_m\n")
        rejections = {"not_found": 0, "truncated": 0}
        by_eye = {f"{e}_{s}": 0 for e in ("left", "right") for s in ("not_found", "truncated")}
        attempts_total = 0
        rps_replaced = 0
        render_s = 0.0
        renders = 0
        rp_list = [np.asarray(p, dtype=float) for p in rps]
        with writer, truth_fh, tqdm(total=config.samples, desc="sim-dataset", unit="sample",
                                    disable=not progress) as bar:
            rp_index = 0
            while rp_index < len(rp_list):
                p = rp_list[rp_index]
                want = per_rp[rp_index]
                try:
                    try:
                        motors = placer_command(root_T_base, p)
                    except kin.UnreachableError as exc:
                        raise WorkspaceError(str(exc)) from None
                    world.set_placer_motors_deg(motors)
                except WorkspaceError as exc:
                    if config.reference_points_m is not None:
                        raise SamplerError(f"reference point {rp_index}: {exc}") from None
                    log.info("reference point %d unreachable in the world (%s): replaced", rp_index, exc)
                    rp_list[rp_index] = draw_reference_points(1, lo, hi, rp_rng, root_T_base, "random")[0]
                    rps_replaced += 1
                    continue
                # the label: what the placer's encoders say, through the nominal model and the registration
                motors_read = {n: world.placer_motors_deg()[n] for n in kin.KATANA_MOTOR_NAMES}
                label_placer, label_root = placer_label(root_T_base, motors_read)
                block_true = np.asarray(world.true_block_position_root(), dtype=float)  # scoring only
                got = 0
                abandoned = False
                while got < want:
                    attempts = 0
                    while True:
                        attempts += 1
                        attempts_total += 1
                        pose = poses.sample(label_root)
                        world.set_humanoid_pose_deg(pose)
                        t0 = time.perf_counter()
                        pair = renderer.render_pair()
                        render_s += time.perf_counter() - t0
                        renders += 1
                        left = detector.detect(pair.left)
                        right = detector.detect(pair.right)
                        reason = _reject_reason(left, right)
                        if reason is None:
                            break
                        rejections[reason] += 1
                        for eye, det in (("left", left), ("right", right)):
                            if not det.found:
                                by_eye[f"{eye}_{det.status.value}"] += 1
                        if attempts >= config.max_attempts_per_sample:
                            abandoned = True
                            break
                    if abandoned:
                        break
                    enc = quantise_encoders(
                        {n: pose[n] for n in JOINT_NAMES}, enc_rng, config.encoder_noise_ticks
                    )
                    row = {
                        "rp_id": rp_index,
                        "t_s": float(world.clock.now()),
                        "reachable": None,
                        "left_area_px": left.area_px,
                        "right_area_px": right.area_px,
                        "attempts": attempts,
                    }
                    row.update(zip(FEATURE_NAMES, feature_vector(left.box, right.box, enc).tolist(), strict=True))
                    row.update(zip(TARGET_NAMES, label_root.tolist(), strict=True))
                    row.update(zip(PLACER_TARGET_NAMES, label_placer.tolist(), strict=True))
                    row.update(zip(PLACER_MOTOR_COLUMNS, (motors_read[n] for n in kin.KATANA_MOTOR_NAMES), strict=True))
                    writer.append(row)
                    truth_fh.write(",".join(f"{v:.6f}" for v in block_true) + "\n")
                    got += 1
                    bar.update(1)
                if abandoned:
                    if config.reference_points_m is not None:
                        raise SamplerError(
                            f"reference point {rp_index}: the block was not seen in {config.max_attempts_per_sample} "
                            "poses in a row"
                        )
                    # The block is hidden from every pose we try there: move the rest of its samples to
                    # a fresh point (counted), keep what was collected under the old id.
                    rps_replaced += 1
                    log.info("reference point %d: block not seen in %d poses; replaced", rp_index,
                             config.max_attempts_per_sample)
                    per_rp[rp_index] = got
                    per_rp.append(want - got)
                    rp_list.append(draw_reference_points(1, lo, hi, rp_rng, root_T_base, "random")[0])
                rp_index += 1
            elapsed = time.perf_counter() - t_start
            writer.update_meta(
                samples=writer.rows,
                reference_points=len(rp_list),
                reference_points_root_m=[p.tolist() for p in rp_list],
                attempts=attempts_total,
                rejections=rejections,
                rejections_by_eye=by_eye,
                rps_replaced=rps_replaced,
                render_ms_mean=1000.0 * render_s / max(renders, 1),
            )
        return SamplerReport(
            folder=out_dir,
            samples=config.samples,
            reference_points=len(rp_list),
            attempts=attempts_total,
            rejections=rejections,
            rejections_by_eye=by_eye,
            rps_replaced=rps_replaced,
            renderer=renderer.renderer,
            render_ms_mean=1000.0 * render_s / max(renders, 1),
            elapsed_s=elapsed,
        )
    finally:
        if renderer is not None:
            renderer.close()
        world.close()



# --------------------------------------------------------------------------------------------------
# the hand marker shown at given poses (for a registration estimated from data)


@dataclass(frozen=True)
class MarkerView:
    """One pose of the hand-marker procedure: features (both marker boxes and the encoders, as the
    localiser takes them) and every humanoid joint's encoder reading (deg)."""

    features: np.ndarray
    joints_deg: dict[str, float]


def observe_hand_marker(
    instance: RobotInstance,
    poses_deg: Sequence[Mapping[str, float]],
    seed: int = 0,
    renderer: str = "tiny",
    encoder_noise_ticks: float = 1.0,
    image_noise_std: float = 2.0,
    detector: Detector | None = None,
) -> tuple[list[MarkerView], int]:
    """The humanoid at each of ``poses_deg`` (encoder angles; planned by the caller with the nominal
    model), the placer parked; returns the views where the marker is found whole in both eyes, and
    how many poses were not. Nothing here reads the truth."""
    from calibrationless.vision import MarkerDetector

    detector = detector or MarkerDetector()
    rng = np.random.default_rng(int(seed))
    views: list[MarkerView] = []
    missed = 0
    with World(instance=instance) as world, StereoRenderer(world, renderer=renderer, noise_std=image_noise_std,
                                                          seed=int(seed) + 1) as cams:
        world.set_placer_motors_deg({n: kin.KATANA_PARK_DEG[n] for n in kin.KATANA_MOTOR_NAMES})
        for pose in poses_deg:
            full = {**kin.HUMANOID_HOME_DEG, **{n: float(v) for n, v in pose.items()}}
            world.set_humanoid_pose_deg(full)
            pair = cams.render_pair()
            left, right = detector.detect(pair.left), detector.detect(pair.right)
            if not (left.found and right.found):
                missed += 1
                continue
            enc = quantise_encoders(full, rng, encoder_noise_ticks)
            f = feature_vector(left.box, right.box, {n: enc[n] for n in JOINT_NAMES})
            views.append(MarkerView(np.asarray(f, dtype=float), enc))
    return views, missed
