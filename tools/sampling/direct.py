"""The direct sampler's run: stereo detections, encoder readings and ground truth straight from the world.

More in ``docs/modules.md`` (section ``tools.sampling.direct``).
"""

from __future__ import annotations

import importlib.metadata
import logging
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from calibrationless.dataset import DatasetWriter
from calibrationless.features import FEATURE_NAMES, JOINT_NAMES, TARGET_NAMES, feature_vector
from calibrationless.vision import Detection, DetectionStatus, Detector, RedBlockDetector
from drivers import description as desc
from sim_devices.instance import RobotInstance
from sim_devices.render import RenderError, StereoRenderer
from sim_devices.world import WorkspaceError, World
from tools.sampling.config import (
    ENCODER_TICKS_PER_DEG,
    INSTANCE_FILE,
    LABEL_SOURCE,
    PLACER_MOTOR_COLUMNS,
    PLACER_TARGET_NAMES,
    TRUTH_FILE,
    SamplerConfig,
    SamplerError,
    sim_scaling,
)
from tools.sampling.placer import (
    default_registration,
    draw_reference_points,
    placer_command,
    placer_label,
    reachable,
)
from tools.sampling.poses import PoseSampler, quantise_encoders

log = logging.getLogger(__name__)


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
    on_sample: Callable[[int], None] | None = None,
) -> SamplerReport:
    """Render ``config.samples`` samples on ``instance`` and write them as a dataset folder.

    ``registration`` (``method``, ``root_T_placer_base`` and its details) places the labels in the
    root frame; default :func:`default_registration`. ``on_sample(n)`` is called after the n-th
    sample is written (progress reports, fault injection).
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
            if not reachable(root_T_base, p):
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
                    except desc.UnreachableError as exc:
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
                motors_read = {n: world.placer_motors_deg()[n] for n in desc.KATANA_MOTOR_NAMES}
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
                    row.update(zip(PLACER_MOTOR_COLUMNS, (motors_read[n] for n in desc.KATANA_MOTOR_NAMES),
                                   strict=True))
                    writer.append(row)
                    truth_fh.write(",".join(f"{v:.6f}" for v in block_true) + "\n")
                    got += 1
                    bar.update(1)
                    if on_sample is not None:
                        on_sample(writer.rows)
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
