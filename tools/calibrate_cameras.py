"""``calibrate-cameras``: calibrate the humanoid's two cameras from checkerboard views, as a lab does.

    calibrate-cameras --devices sim --out cal.json [--views 20] [--board 9x6] [--square-mm 25]
    calibrate-cameras --devices my-lab.toml --out cal.json      (a person shows the board)

The head turns to look at the workspace (``--look-at``, nominal model) and stays still. The board
is shown at many poses: on hardware a person holds or props it where the prompt says and presses
Enter; in simulation a printed-board model is put at the same kind of poses in the world. Every
stereo pair comes through the camera drivers; OpenCV finds the corners, ``cv2.calibrateCamera``
fits each eye and ``cv2.stereoCalibrate`` the right camera's pose in the left one's frame. The
calibration file (versioned JSON) feeds ``reach-demo --localiser geometric-calibrated``. In
simulation the result is also scored against the instance's true cameras (report only).
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path
from typing import Any

import numpy as np

from calibrationless.camera_calibration import (
    BoardSpec,
    CalibrationError,
    CalibrationFileError,
    StereoCalibration,
    calibrate_stereo,
)
from controller.camera_calibration import ViewCounts, board_poses_in_view, collect_views, read_joints_deg
from controller.gaze import look_at
from drivers.base import DeviceError
from drivers.profile import ProfileError
from tools.cli_options import add_devices_argument
from tools.logsetup import init_logging
from tools.profile_args import add_set_option, profile_overrides
from tools.scoring import calibration_truth_report

PROG = "calibrate-cameras"
log = logging.getLogger(PROG)

DEFAULT_LOOK_AT_M = (-0.36, -0.06, 0.06)  # the middle of the reference-point workspace (root frame)


class UsageError(ValueError):
    pass


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog=PROG, description=__doc__.splitlines()[0])
    add_devices_argument(ap.add_mutually_exclusive_group(), default=None, old=("--profile",))
    add_set_option(ap)
    ap.add_argument("--out", type=Path, required=True, help="calibration file to write (JSON)")
    ap.add_argument("--views", type=int, default=20, help="usable stereo views to collect (default 20)")
    ap.add_argument("--max-presentations", type=int, default=None,
                    help="board presentations before giving up (default 3 x views)")
    ap.add_argument("--board", default="9x6", help="inner corners, columns x rows (default 9x6)")
    ap.add_argument("--square-mm", type=float, default=25.0, help="square size in mm (default 25)")
    ap.add_argument("--look-at", default=None, help="root-frame point x,y,z (m) the head looks at while calibrating")
    ap.add_argument("--seed", type=int, default=0, help="seed of the board poses (default 0)")
    ap.add_argument("--instance-seed", type=int, default=None, help="simulation: the robot instance's seed")
    ap.add_argument("--renderer", choices=("auto", "tiny", "egl"), default=None, help="simulation: renderer")
    ap.add_argument("--quiet", action="store_true", help="no progress bar")
    ap.add_argument("-v", "--verbose", action="store_true")
    return ap


def parse_board(text: str, square_mm: float) -> BoardSpec:
    try:
        cols, rows = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise UsageError(f"--board: expected COLSxROWS inner corners such as 9x6, got {text!r}") from None
    board = BoardSpec(cols, rows, square_mm / 1000.0)
    try:
        board.validate()
    except ValueError as exc:
        raise UsageError(f"--board/--square-mm: {exc}") from None
    return board


def parse_point(text: str | None) -> np.ndarray:
    if text is None:
        return np.array(DEFAULT_LOOK_AT_M)
    try:
        p = np.array([float(v) for v in text.split(",")])
    except ValueError:
        p = np.array([])
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise UsageError(f"--look-at: expected x,y,z in metres, got {text!r}")
    return p


def hold_head(wc: Any, point_root_m: np.ndarray) -> dict[str, float]:
    """Turn the head to look at ``point_root_m`` (nominal model) and wait until it is still."""
    joints = wc.joints
    for bus in wc.humanoid.buses.values():
        bus.activate()
    now = read_joints_deg(joints)
    target = look_at(point_root_m, now)
    joints.move_to(target)
    joints.wait_until_done(list(target), timeout_s=15.0)
    return read_joints_deg(joints)


class SimPresenter:
    """Simulation: the board model is put at each planned pose (what a person does by hand)."""

    def __init__(self, host: Any, board: BoardSpec, poses: list[np.ndarray]) -> None:
        from sim_devices.board import SimBoard
        from sim_devices.models.board import BoardModel

        self.board = SimBoard(host.world, BoardModel(board.inner_cols, board.inner_rows, board.square_m))
        self.poses = poses

    def __call__(self, k: int) -> bool:
        if k >= len(self.poses):
            return False
        self.board.place_root(self.poses[k])
        return True

    def close(self) -> None:
        self.board.remove()


class OperatorPresenter:
    """Hardware: a person shows the board where the prompt asks and presses Enter ('q' ends)."""

    def __init__(self, poses: list[np.ndarray], head_joints: dict[str, float]) -> None:
        self.poses = poses

    def __call__(self, k: int) -> bool:
        if k >= len(self.poses):
            return False
        p = self.poses[k][:3, 3]
        tilt = np.degrees(np.arccos(np.clip(-self.poses[k][2, 2], -1, 1)))
        answer = input(f"view {k + 1}: hold the board still about ({p[0]:.2f}, {p[1]:.2f}, {p[2]:.2f}) m (root), "
                       f"tilted about {tilt:.0f} deg, fully in both eyes; Enter (q to finish): ")
        return answer.strip().lower() != "q"

    def close(self) -> None:
        pass


def calibrate_workcell(wc: Any, board: BoardSpec, views: int, max_presentations: int, seed: int,
                       look_at_root_m: np.ndarray, quiet: bool = True) -> tuple[StereoCalibration, ViewCounts]:
    """The whole procedure on an open workcell (simulated or real); raises ``CalibrationError``."""
    if wc.stereo is None:
        raise UsageError(f"{wc.profile.label}: no [stereo] camera pair to calibrate")
    head = hold_head(wc, look_at_root_m)
    rng = np.random.default_rng(seed)
    poses = board_poses_in_view(head, max_presentations, rng, board)
    presenter = SimPresenter(wc.host, board, poses) if wc.host is not None else OperatorPresenter(poses, head)
    bar = None
    if not quiet:
        from tqdm import tqdm

        bar = tqdm(total=views, unit="view", desc="calibrate", dynamic_ncols=True)

    def progress(c: ViewCounts) -> None:
        if bar is not None:
            bar.n = c.accepted
            bar.set_postfix(shown=c.presented, refresh=True)

    try:
        found, counts = collect_views(wc.stereo, wc.joints, presenter, board, views, max_presentations,
                                      progress=progress)
    finally:
        presenter.close()
        if bar is not None:
            bar.close()
    if counts.image_size_px is None:
        raise CalibrationError("calibration: no image was taken")
    cal = calibrate_stereo(found, board, counts.image_size_px)
    return cal, counts


def calibrate_sim_instance(instance_seed: int, views: int = 20, seed: int = 0, renderer: str = "auto",
                           board: BoardSpec | None = None, sim: dict | None = None) -> StereoCalibration:
    """The command's path on the simulated workcell of instance ``instance_seed`` (for benchmarks)."""
    from drivers.workcell import open_workcell

    options = {"seed": int(instance_seed), "renderer": renderer, **(sim or {})}
    with open_workcell("sim", sim_options=options) as wc:
        cal, _ = calibrate_workcell(wc, board or BoardSpec(), views, 3 * views, seed, np.array(DEFAULT_LOOK_AT_M))
    return cal


def run(args: argparse.Namespace) -> int:
    from drivers.workcell import open_workcell

    if args.views < 4:
        raise UsageError(f"--views must be >= 4 (got {args.views})")
    board = parse_board(args.board, args.square_mm)
    point = parse_point(args.look_at)
    max_pres = args.max_presentations if args.max_presentations is not None else 3 * args.views
    if max_pres < args.views:
        raise UsageError(f"--max-presentations must be >= --views (got {max_pres})")
    if not args.out.parent.exists():
        raise UsageError(f"{args.out.parent}: folder does not exist")
    profile: str | Path = args.devices or "sim"
    sim: dict[str, Any] = {}
    if args.instance_seed is not None:
        sim["seed"] = args.instance_seed
    if args.renderer is not None:
        sim["renderer"] = args.renderer
    with open_workcell(profile, sim_options=sim or None, overrides=profile_overrides(args)) as wc:
        if sim and wc.host is None:
            raise UsageError("--instance-seed/--renderer apply to a simulated workcell only")
        cal, counts = calibrate_workcell(wc, board, args.views, max_pres, args.seed, point, quiet=args.quiet)
        cal.save(args.out)
        rows = [
            ("calibration", str(args.out)),
            ("views", f"{cal.views} used of {counts.presented} shown (missed left {counts.missed_left}, "
                      f"right {counts.missed_right}, camera errors {counts.camera_errors})"),
            ("reprojection rms px", ", ".join(f"{k} {v:.3f}" for k, v in cal.rms_px.items())),
        ]
        for eye in ("left", "right"):
            c = cal.cameras[eye]
            rows.append((f"{eye} camera", f"fx {c.fx_px:.2f} fy {c.fy_px:.2f} cx {c.cx_px:.2f} cy {c.cy_px:.2f} "
                                          f"k1 {c.k1:.4f} k2 {c.k2:.4f} p1 {c.p1:.5f} p2 {c.p2:.5f}"))
        rows.append(("baseline", f"{np.linalg.norm(cal.left_T_right[:3, 3]) * 1e3:.2f} mm"))
        if wc.host is not None:
            truth = calibration_truth_report(wc.host, cal)
            for eye in ("left", "right"):
                rows.append((f"{eye} - truth (sim)", " ".join(f"{k} {v:+.3f}" for k, v in truth[eye].items())))
            s = truth["stereo"]
            rows.append(("stereo - truth (sim)", f"{s['translation_error_mm']:.3f} mm, {s['rotation_error_deg']:.4f} "
                                                 "deg"))
    width = max(len(k) for k, _ in rows)
    for k, v in rows:
        print(f"{k:<{width}}  {v}")
    return 0


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    init_logging(args.verbose)
    try:
        return run(args)
    except (UsageError, CalibrationError, CalibrationFileError, ProfileError, DeviceError, OSError) as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())

