"""The simulated host: one world and the emulators that sit behind a simulated profile's wires.

More in ``docs/modules.md`` (section ``sim_devices.host``).
"""

from __future__ import annotations

import itertools
import logging
import os
import zlib
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

import cv2
import numpy as np

from drivers.base import Clock
from drivers.camera import virtual as video_nodes
from drivers.profile import DeviceSection, Profile, ProfileError, from_table
from sim_devices.cameras import CameraFaults, SimCamera

log = logging.getLogger(__name__)

_host_ids = itertools.count(1)


@dataclass
class HostOptions:
    """The ``[sim]`` table of a profile (plus overrides), validated."""

    host: str = "sim_devices.host:start"
    seed: int = 0
    instance: str = ""  # a RobotInstance JSON file; "" = sampled from the seed ("nominal" = no perturbation)
    renderer: Literal["tiny", "egl", "auto"] = "auto"
    render: Literal["lazy", "eager"] = "lazy"
    camera_phase_s: tuple[float, float] = (0.0, 0.001)
    camera_latency_s: float = 0.04  # exposure -> delivery to the driver (transport)
    camera_timestamp: Literal["exposure", "receipt"] = "exposure"  # what the device stamps on a frame
    noise_std: float = 2.0
    distortion: bool = True
    render_canvas: str = "full"  # a name of sim_devices.render.CANVAS_LIMITS_PX
    katana_calibrated: bool = False  # start the placer controller already calibrated
    pace_serial: bool = False  # pace serial replies at the baud rate on the wall clock
    humanoid_pose_deg: dict[str, float] = field(default_factory=dict)
    placer_motors_deg: dict[str, float] = field(default_factory=dict)
    faults: dict[str, dict] = field(default_factory=dict)

    def validate(self) -> None:
        unknown = set(self.faults) - {"can", "katana", "dxl", "cameras"}
        if unknown:
            raise ValueError(f"faults.{sorted(unknown)[0]}: unknown emulator (expected can, katana, dxl, cameras)")
        if self.noise_std < 0:
            raise ValueError(f"noise_std: expected >= 0, got {self.noise_std}")
        if not 0.0 <= self.camera_latency_s < 1.0:
            raise ValueError(f"camera_latency_s: expected a latency in [0, 1) s, got {self.camera_latency_s}")
        if self.camera_timestamp not in ("exposure", "receipt"):
            raise ValueError(f"camera_timestamp: expected 'exposure' or 'receipt', got {self.camera_timestamp!r}")


class GroundTruth:
    """Sim-only truth for scoring (never for control): a read-only view of the world."""

    def __init__(self, world: Any) -> None:
        self._world = world

    @property
    def instance(self) -> Any:
        return self._world.instance

    def block_position_root(self) -> np.ndarray:
        return self._world.true_block_position_root()

    def block_pose_root(self) -> np.ndarray:
        return self._world.true_block_pose_root()

    def eye_pose_root(self, eye: str) -> np.ndarray:
        return self._world.true_eye_pose_root(eye)

    def cameras(self) -> dict:
        return self._world.true_cameras()

    def placer_base_root(self) -> np.ndarray:
        return self._world.root_T_placer_base.copy()

    def humanoid_joints_deg(self) -> dict[str, float]:
        return self._world.humanoid_joints_deg()

    def placer_motors_deg(self) -> dict[str, float]:
        return self._world.placer_motors_deg()

    def min_distances(self) -> dict[str, float]:
        return self._world.true_min_distances()

    def contacts(self, margin_m: float = 0.0) -> list:
        return self._world.true_contacts(margin_m)

    @property
    def contact_events(self) -> list:
        return list(self._world.contact_events)

    @property
    def placer_collided(self) -> bool:
        return bool(self._world.placer_collided)


class SimHost:
    """A running world and its emulators; ``endpoints`` is what the profile's devices connect to."""

    def __init__(self, world: Any, renderer: Any, options: HostOptions, scene: Any = None) -> None:
        self.world = world
        self.renderer = renderer
        self.scene = scene  # the world's recent states, for frames shown at their exposure
        self.options = options
        self.clock: Clock = world.clock
        self.endpoints: dict[str, Any] = {}
        self.emulators: dict[str, Any] = {}
        self.ground_truth = GroundTruth(world)
        self._nodes: list[str] = []
        self._closed = False

    def fault_counts(self) -> dict[str, dict]:
        """What every emulator injected, by emulator and kind."""
        out: dict[str, dict] = {}
        for name, emu in self.emulators.items():
            if isinstance(emu, SimCamera):
                out[name] = emu.counters.as_dict()
            elif hasattr(emu, "fault_counts"):
                out[name] = dict(emu.fault_counts)
            elif hasattr(emu, "counters"):
                out[name] = dict(emu.counters)
        return out

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        for node in self._nodes:
            video_nodes.unregister_node(node)
        for name, emu in reversed(list(self.emulators.items())):
            try:
                emu.close()
            except Exception as exc:  # closing must go on whatever one emulator does
                log.warning("closing emulator %s: %s", name, exc)
        self.world.close()

    def __enter__(self) -> SimHost:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _derived_seed(seed: int, what: str) -> int:
    return (int(seed) * 1_000_003 + zlib.crc32(what.encode())) & 0x7FFFFFFF


def _fault_table(opts: HostOptions, kind: str, what: str) -> dict:
    table = dict(opts.faults.get(kind, {}))
    table.setdefault("seed", _derived_seed(opts.seed, what))
    return table


def _options(profile: Profile, options: Mapping[str, Any]) -> HostOptions:
    try:
        return from_table(HostOptions, dict(options), f"{profile.label}: [sim]")
    except ValueError as exc:
        raise ProfileError(str(exc)) from None


def _keys(section: DeviceSection) -> list[str]:
    return sorted({key for _, key in section.placeholders()})


def _provisional(section: DeviceSection, value: str) -> dict[str, str]:
    return {k: value for k in _keys(section)}


def _make_world(profile: Profile, opts: HostOptions) -> Any:
    from sim_devices.instance import RobotInstance
    from sim_devices.world import World

    if opts.instance == "nominal":
        instance = RobotInstance.nominal()
    elif opts.instance:
        instance = RobotInstance.load(opts.instance)
    else:
        instance = RobotInstance.sample(opts.seed)
    return World(instance, renderer=opts.renderer, humanoid_pose_deg=opts.humanoid_pose_deg or None,
                 placer_motors_deg=opts.placer_motors_deg or None, description_files=profile.description_files)


def _frame_source(renderer: Any, eye: str, native: tuple[int, int]):
    def source(timestamp_s: float, width_px: int, height_px: int) -> np.ndarray:
        img = renderer.render_eye(eye)
        if (width_px, height_px) != native:
            img = cv2.resize(img, (width_px, height_px), interpolation=cv2.INTER_AREA)
        return img

    return source


def start(profile: Profile, options: Mapping[str, Any] | None = None) -> SimHost:
    """Start the world and an emulator for every device of ``profile``; see the module docstring."""
    from sim_devices.render import SceneHistory, StereoRenderer

    opts = _options(profile, options if options is not None else (profile.sim or {}))
    world = _make_world(profile, opts)
    try:
        renderer = StereoRenderer(world, noise_std=opts.noise_std, seed=_derived_seed(opts.seed, "render"),
                                  distortion=opts.distortion, max_canvas_px=opts.render_canvas)
        scene = SceneHistory(world, span_s=max(1.0, 4.0 * opts.camera_latency_s))
        host = SimHost(world, renderer, opts, scene)
    except BaseException:
        world.close()
        raise
    try:
        _start_emulators(host, profile, opts)
    except BaseException:
        host.close()
        raise
    log.info("simulated host up: %s", ", ".join(f"{k}={v}" for k, v in host.endpoints.items()))
    return host


def _start_emulators(host: SimHost, profile: Profile, opts: HostOptions) -> None:
    world, clock = host.world, host.clock
    prefix = f"sim{os.getpid()}-{next(_host_ids)}"

    for part, s in profile.joints.items():
        what = f"joints.{part}"
        if s.type == "can_joints":
            from sim_devices.can_boards import CanBoardsEmulator
            from sim_devices.can_faults import CanFaultConfig

            channel = f"{prefix}-can-{part}"
            cfg = s.config(_provisional(s, channel))
            faults = CanFaultConfig.from_dict(_fault_table(opts, "can", what),
                                              where=f"{profile.label}: [sim.faults.can]")
            emu = CanBoardsEmulator(world.humanoid, cfg, clock, channel=channel, faults=faults).start()
            host.emulators[what] = emu
            host.endpoints.update(_provisional(s, channel))
        elif s.type == "dynamixel":
            from sim_devices.dxl_servo import servo_specs_from_config
            from sim_devices.dxl_servos import DxlFaults, DxlServoChain

            cfg = s.config(_provisional(s, "pending"))
            servos = servo_specs_from_config(cfg)
            faults = _parse(DxlFaults, _fault_table(opts, "dxl", what), f"{profile.label}: [sim.faults.dxl]")
            emu = DxlServoChain(world.humanoid, clock, servos, baudrate=cfg.baudrate, pace=opts.pace_serial,
                                faults=faults).start()
            host.emulators[what] = emu
            host.endpoints.update(_provisional(s, emu.port))
        else:
            raise ProfileError(f"{s.where} type: the simulated host has no emulator for {s.type!r}")

    if profile.placer is not None:
        s = profile.placer
        if s.type != "katana":
            raise ProfileError(f"{s.where} type: the simulated host has no emulator for {s.type!r}")
        from sim_devices.katana_config import KatanaFirmwareConfig, SerialFaults
        from sim_devices.katana_fw import KatanaFirmware

        cfg = s.config(_provisional(s, "pending"))
        fw_cfg = KatanaFirmwareConfig(address=cfg.address, baudrate=cfg.baudrate, pace=opts.pace_serial,
                                      motors=cfg.motors, calibrated=opts.katana_calibrated)
        faults = _parse(SerialFaults, _fault_table(opts, "katana", "placer"), f"{profile.label}: [sim.faults.katana]")
        fw = KatanaFirmware(world.placer, clock, config=fw_cfg, collided=lambda: bool(world.placer_collided),
                            clear_collided=world.clear_placer_collision, faults=faults).start()
        host.emulators["placer"] = fw
        host.endpoints.update(_provisional(s, fw.port))

    eyes = {}
    if profile.stereo is not None:
        eyes = {profile.stereo.left: "left", profile.stereo.right: "right"}
    for name, s in profile.cameras.items():
        if s.type not in ("virtual", "network"):
            raise ProfileError(f"{s.where} type: the simulated host has no emulator for {s.type!r}")
        eye = eyes.get(name)
        if eye is None:
            raise ProfileError(f"{s.where}: the simulated host renders the two eyes only; [stereo] does not name "
                               f"camera {name!r}")
        intr = host.renderer.cameras[eye]
        native = (int(intr.width_px), int(intr.height_px))
        faults = _parse(CameraFaults, _fault_table(opts, "cameras", f"cameras.{name}"),
                        f"{profile.label}: [sim.faults.cameras]")
        cam = SimCamera(name, _frame_source(host.renderer, eye, native), clock,
                        sizes=((native[0] // 2, native[1] // 2), native),
                        phase_s=opts.camera_phase_s[0 if eye == "left" else 1], faults=faults, render=opts.render,
                        latency_s=opts.camera_latency_s, timestamp=opts.camera_timestamp, scene=host.scene)
        host.emulators[f"cameras.{name}"] = cam
        if s.type == "network":  # the camera behind a real transport: MJPEG over HTTP on the loopback
            from drivers.base import MonotonicClock
            from sim_devices.camera_stream import MjpegStreamServer

            # a network camera free-runs on its own time, as an IP camera does (not in lockstep)
            cam = SimCamera(name, _frame_source(host.renderer, eye, native), MonotonicClock(),
                            sizes=((native[0] // 2, native[1] // 2), native), faults=faults, render="eager")
            host.emulators[f"cameras.{name}"] = cam

            want = s.config(_provisional(s, "http://127.0.0.1/pending"))
            server = MjpegStreamServer(cam, width_px=want.width_px, height_px=want.height_px, fps=want.fps).start()
            host.emulators[f"cameras.{name}.stream"] = server
            host.endpoints.update(_provisional(s, server.url))
            continue
        node = f"{prefix}-video-{name}"
        video_nodes.register_node(node, cam)
        host._nodes.append(node)
        host.endpoints.update(_provisional(s, node))


def _parse(cls: type, table: Mapping[str, Any], where: str) -> Any:
    try:
        return from_table(cls, table, where)
    except ValueError as exc:
        raise ProfileError(str(exc)) from None
