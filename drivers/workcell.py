"""The workcell: the humanoid (stereo camera + joint buses) and the placer arm, opened from a profile.

More in ``docs/modules.md`` (section ``drivers.workcell``).
"""

from __future__ import annotations

import logging
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from drivers.base import Clock, Device, DeviceError, DeviceTimeout, LimitError, MonotonicClock, Reading
from drivers.camera.base import Camera
from drivers.camera.config import CameraConfig
from drivers.camera.stereo import StereoCamera
from drivers.joints import Joints
from drivers.profile import JointLimits, Profile, ProfileError, load_profile, resolve_dotted

log = logging.getLogger(__name__)


class SimHostHandle(Protocol):
    """What a ``[sim] host`` entry point returns (see the module docstring)."""

    endpoints: Mapping[str, Any]
    clock: Clock

    def close(self) -> None: ...


class HumanoidJoints:
    """All joint buses of the humanoid behind one face: reads merge, moves split per bus.

    Each bus (a :class:`~drivers.joints.Joints`: CAN ``JointBus``, ``DynamixelJoints``) keeps its own
    limits and staleness rules; ``move_to`` checks every target against the profile's limits before
    sending anything, so a move that spans several buses is refused as a whole.
    """

    def __init__(self, buses: Mapping[str, Joints], limits: Mapping[str, JointLimits], clock: Clock) -> None:
        self.buses: dict[str, Joints] = dict(buses)
        self.limits = dict(limits)
        self.clock = clock
        self._bus_of: dict[str, str] = {}
        for part, bus in self.buses.items():
            for j in bus.joint_names:
                self._bus_of[j] = part

    @property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(self._bus_of)

    def bus_for(self, joint: str) -> Joints:
        try:
            return self.buses[self._bus_of[joint]]
        except KeyError:
            raise KeyError(f"no humanoid joint named {joint!r} (have: {', '.join(self._bus_of)})") from None

    def _group(self, names: Iterable[str] | None) -> dict[str, list[str]]:
        groups: dict[str, list[str]] = {}
        for j in self.joint_names if names is None else names:
            self.bus_for(j)
            groups.setdefault(self._bus_of[j], []).append(j)
        return groups

    def position(self, joint: str) -> Reading[float]:
        return self.bus_for(joint).position(joint)

    def positions(self, names: Iterable[str] | None = None) -> dict[str, Reading[float]]:
        """Latest timestamped position (deg) of each joint; the buses raise if one is stale."""
        out: dict[str, Reading[float]] = {}
        for part, js in self._group(names).items():
            got = self.buses[part].positions()
            for j in js:
                out[j] = got[j]
        return out

    def is_stale(self, joint: str) -> bool:
        return bool(self.bus_for(joint).is_stale(joint))

    def check_targets(self, targets_deg: Mapping[str, float], speeds_deg_s: Mapping[str, float] | float | None) -> None:
        """``LimitError`` for any target outside the profile's limits or speed over its maximum."""
        for j, deg in targets_deg.items():
            self.bus_for(j)
            lim = self.limits.get(j)
            if lim is None:
                continue
            if not np.isfinite(deg) or not lim.contains(float(deg)):
                raise LimitError(f"{j}: target {deg} deg outside [{lim.min_deg}, {lim.max_deg}]")
            speed = speeds_deg_s.get(j) if isinstance(speeds_deg_s, Mapping) else speeds_deg_s
            if speed is not None and not (0 < float(speed) <= lim.max_speed_deg_s):
                raise LimitError(f"{j}: speed {speed} deg/s outside (0, {lim.max_speed_deg_s}]")

    def move_to(
        self, targets_deg: Mapping[str, float], speeds_deg_s: Mapping[str, float] | float | None = None
    ) -> None:
        """Start a position move on every bus concerned (non-blocking)."""
        self.check_targets(targets_deg, speeds_deg_s)
        for part, js in self._group(targets_deg).items():
            sub = {j: float(targets_deg[j]) for j in js}
            if isinstance(speeds_deg_s, Mapping):
                spd: Mapping[str, float] | float | None = {j: speeds_deg_s[j] for j in js if j in speeds_deg_s} or None
            else:
                spd = speeds_deg_s
            self.buses[part].move_to(sub, spd)

    def motion_done(self, names: Iterable[str] | None = None) -> bool:
        return all(self._bus_done(part, js) for part, js in self._group(names).items())

    def _bus_done(self, part: str, joints: list[str]) -> bool:
        bus = self.buses[part]
        done = getattr(bus, "motion_done", None)
        if callable(done):
            return bool(done(joints))
        moving = getattr(bus, "is_moving", None)
        if callable(moving):
            return not moving()
        raise DeviceError(f"joint bus {part!r} cannot report whether its joints have stopped")

    def wait_until_done(
        self, names: Iterable[str] | None = None, timeout_s: float = 10.0, poll_s: float = 0.01
    ) -> None:
        """Wait on the clock until every named joint has stopped; ``DeviceTimeout`` otherwise."""
        names = list(self.joint_names if names is None else names)
        deadline = self.clock.now() + timeout_s
        while not self.motion_done(names):
            if self.clock.now() >= deadline:
                raise DeviceTimeout(f"joints still moving after {timeout_s:g} s: {', '.join(names)}")
            self.clock.sleep(poll_s)

    def stop(self, names: Iterable[str] | None = None) -> None:
        """Stop every named joint (all by default), on every bus, even if one bus fails."""
        errors = []
        for part, js in self._group(names).items():
            try:
                self.buses[part].stop(js)
            except DeviceError as exc:
                errors.append(f"{part}: {exc}")
        if errors:
            raise DeviceError("stop failed on " + "; ".join(errors))


@dataclass
class Humanoid:
    """The humanoid side of the workcell: its joint buses and its stereo camera."""

    buses: dict[str, Any]
    joints: HumanoidJoints
    stereo: StereoCamera | None


class Workcell:
    """Every device of a profile, with its limits; ``connect()`` / ``activate()`` / ``close()``."""

    def __init__(
        self,
        profile: Profile,
        clock: Clock,
        buses: Mapping[str, Any],
        placer: Any | None,
        cameras: Mapping[str, tuple[Camera, CameraConfig]],
        stereo: StereoCamera | None,
        host: Any | None = None,
    ) -> None:
        self.profile = profile
        self.clock = clock
        self.host = host
        self.placer = placer
        self.cameras = {name: cam for name, (cam, _) in cameras.items()}
        self._camera_configs = {name: cfg for name, (_, cfg) in cameras.items()}
        self.stereo = stereo
        self.limits: dict[str, JointLimits] = dict(profile.limits)
        self.humanoid = Humanoid(dict(buses), HumanoidJoints(buses, self.limits, clock), stereo)
        self.root_T_placer_base: np.ndarray = profile.root_T_placer_base.copy()
        self.model = profile.model
        self.placer_model = profile.placer_model
        self.granted_formats: dict[str, Any] = {}
        self._connected = False

    @property
    def joints(self) -> HumanoidJoints:
        return self.humanoid.joints

    def devices(self) -> dict[str, Device]:
        out: dict[str, Device] = {f"joints.{part}": bus for part, bus in self.humanoid.buses.items()}
        if self.placer is not None:
            out["placer"] = self.placer
        out.update({f"cameras.{name}": cam for name, cam in self.cameras.items()})
        return out

    @property
    def is_connected(self) -> bool:
        return self._connected

    def connect(self) -> None:
        """Connect every device and start the cameras; on failure, close what was opened."""
        if self._connected:
            return
        try:
            for name, cam in self.cameras.items():
                self._start_camera(name, cam, self._camera_configs[name])
            if self.stereo is not None:
                self.stereo.connect()
                self.stereo.start()
            for part, bus in self.humanoid.buses.items():
                log.debug("connecting joint bus %s", part)
                bus.connect()
            if self.placer is not None:
                self.placer.connect()
        except BaseException:
            self._close_devices()
            raise
        self._connected = True

    def _start_camera(self, name: str, cam: Camera, cfg: CameraConfig) -> None:
        cam.connect()
        granted = cam.set_format(cfg.width_px, cfg.height_px, cfg.pixelformat)
        if (granted.width_px, granted.height_px, granted.pixelformat) != (cfg.width_px, cfg.height_px, cfg.pixelformat):
            log.warning("camera %s: asked for %dx%d %s, the device granted %s", name, cfg.width_px, cfg.height_px,
                        cfg.pixelformat, granted)
        fps = cam.set_fps(cfg.fps)
        if abs(fps - cfg.fps) > 1e-6:
            log.warning("camera %s: asked for %g fps, the device granted %g", name, cfg.fps, fps)
        cam.timestamp_delay_s = float(getattr(cfg, "timestamp_delay_s", 0.0))
        n = cam.request_buffers(cfg.buffers)
        if n != cfg.buffers:
            log.info("camera %s: asked for %d buffers, got %d", name, cfg.buffers, n)
        self.granted_formats[name] = granted

    def activate(self, calibrate: bool = True) -> None:
        """Allow motion: joint buses in position control; the placer calibrated (if needed) and holding."""
        if not self._connected:
            self.connect()
        for bus in self.humanoid.buses.values():
            bus.activate()
        if self.placer is not None:
            if calibrate and not getattr(self.placer, "calibrated", True):
                self.placer.calibrate()
            self.placer.activate()

    def deactivate(self) -> None:
        for dev in self.devices().values():
            dev.deactivate()

    def _close_devices(self) -> None:
        errors: list[str] = []

        def attempt(what: str, fn) -> None:
            try:
                fn()
            except Exception as exc:  # closing must go on whatever one device does
                errors.append(f"{what}: {exc}")

        if self.stereo is not None:
            attempt("stereo", self.stereo.close)
        for name, cam in self.cameras.items():
            attempt(f"cameras.{name}", cam.close)
        for part, bus in self.humanoid.buses.items():
            attempt(f"joints.{part}", bus.close)
        if self.placer is not None:
            attempt("placer", self.placer.close)
        if errors:
            log.warning("while closing the workcell: %s", "; ".join(errors))

    def close(self) -> None:
        """Close every device, then the simulated host (if any)."""
        try:
            self._close_devices()
        finally:
            self._connected = False
            if self.host is not None:
                host, self.host = self.host, None
                host.close()

    def __enter__(self) -> Workcell:
        self.connect()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def start_sim_host(profile: Profile, options: Mapping[str, Any] | None = None) -> SimHostHandle:
    """Resolve and call the profile's ``[sim] host`` entry point."""
    if profile.sim is None:
        raise ProfileError(f"{profile.label}: no [sim] section, so no simulated host to start")
    entry = profile.sim["host"]
    try:
        start = resolve_dotted(entry)
    except (ImportError, ValueError) as exc:
        raise ProfileError(f"{profile.label}: [sim] host: cannot load {entry!r} ({exc})") from None
    merged = {**profile.sim, **dict(options or {})}
    host = start(profile, merged)
    for attr in ("endpoints", "clock", "close"):
        if not hasattr(host, attr):
            raise ProfileError(f"{profile.label}: [sim] host: {entry} returned an object without {attr!r}")
    return host


def build_workcell(profile: Profile, clock: Clock, endpoints: Mapping[str, Any] | None = None,
                   host: Any | None = None) -> Workcell:
    """Create (not connect) every device of ``profile`` on ``clock``."""
    buses = {}
    for part, s in profile.joints.items():
        buses[part] = s.device_type.create(s.config(endpoints), name=s.section, clock=clock)
    placer = None
    if profile.placer is not None:
        s = profile.placer
        placer = s.device_type.create(s.config(endpoints), name=s.section, clock=clock)
    cameras: dict[str, tuple[Camera, CameraConfig]] = {}
    for name, s in profile.cameras.items():
        cfg = s.config(endpoints)
        cameras[name] = (s.device_type.create(cfg, name=name, clock=clock), cfg)
    stereo = None
    if profile.stereo is not None:
        st = profile.stereo
        stereo = StereoCamera(cameras[st.left][0], cameras[st.right][0], st.max_skew_s, clock=clock,
                              max_pending=st.max_pending)
    return Workcell(profile, clock, buses, placer, cameras, stereo, host=host)


def open_workcell(
    profile: str | Path | Profile,
    *,
    clock: Clock | None = None,
    connect: bool = True,
    sim_options: Mapping[str, Any] | None = None,
    overrides: Mapping[str, Any] | None = None,
) -> Workcell:
    """Load ``profile`` (a built-in name, a path, or a ``Profile``; with ``overrides`` applied), start its
    simulated host if it names one, build every device and (by default) connect them. Closes everything
    on failure."""
    p = load_profile(profile, overrides=overrides)
    host = None
    endpoints = None
    if p.sim is not None:
        if clock is not None:
            raise ValueError(f"{p.label}: a simulated workcell runs on its host's clock; do not pass one")
        host = start_sim_host(p, sim_options)
        endpoints = host.endpoints
        clock = host.clock
    elif sim_options:
        raise ProfileError(f"{p.label}: sim options given, but the profile has no [sim] section")
    clock = clock if clock is not None else MonotonicClock()
    try:
        wc = build_workcell(p, clock, endpoints, host)
    except BaseException:
        if host is not None:
            host.close()
        raise
    if connect:
        try:
            wc.connect()
        except BaseException:
            wc.close()
            raise
    return wc
