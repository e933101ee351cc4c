"""What the collection loop needs from the arm that places the object (``PlacerArm``), what an arm says it
is (``ArmIdentity``), and the serial link's fault counters (``LinkStats``)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

from drivers.base import Reading
from drivers.katana import codec


@dataclass(frozen=True, slots=True)
class ArmIdentity:
    model: str
    firmware_version: int
    revision: int
    identification: str
    motor_versions: tuple[codec.MotorVersion, ...]


@dataclass
class LinkStats:
    """Counters of the serial link, for soak reports: every detected fault is counted."""

    requests: int = 0  # frames written (retries included)
    retries: int = 0
    timeouts: int = 0  # short reads
    crc_errors: int = 0
    protocol_errors: int = 0  # wrong size / letter / firmware error flag
    failures: int = 0  # exchanges that failed after all retries
    late_bytes_dropped: int = 0  # reads that found bytes after a timeout (a late reply, discarded)
    inhibited_refusals: int = 0  # moves refused while motion was inhibited
    splines: int = 0  # spline moves started (0xC7)


@runtime_checkable
class PlacerArm(Protocol):
    """What the collection loop needs from the arm that places the object."""

    motor_names: tuple[str, ...]

    def identify(self) -> ArmIdentity: ...

    @property
    def calibrated(self) -> bool: ...

    def calibrate(self) -> None: ...

    def motor_limits_deg(self) -> dict[str, tuple[float, float]]: ...

    def read_positions_deg(self) -> Reading[dict[str, float]]: ...

    def move_to(
        self, targets_deg: Mapping[str, float], speeds_deg_s: Mapping[str, float] | float | None = None
    ) -> None: ...

    def wait_arrived(self, timeout_s: float | None = None) -> Reading[dict[str, float]]: ...

    def is_moving(self) -> bool: ...

    def stop(self) -> None: ...

    def crashed(self) -> bool: ...

    def clear_crash(self) -> None: ...
