"""The servo chain through dynamixel-sdk: unicast calls retried on lost or corrupt status, SYNC_READ
that a silent servo cannot hide the others behind, SYNC_WRITE, and draining late bytes."""

from __future__ import annotations

import threading
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field

from dynamixel_sdk import COMM_RX_CORRUPT, COMM_RX_TIMEOUT, COMM_SUCCESS, GroupSyncWrite, PacketHandler, PortHandler

from drivers.base import DeviceError, DeviceTimeout, NotConnectedError, ProtocolError
from drivers.dynamixel import protocol as p2
from drivers.dynamixel.config_dynamixel import DynamixelConfig


class BlockingPortHandler(PortHandler):
    """dynamixel-sdk's ``PortHandler`` whose reads wait in ``select`` instead of spinning.

    The SDK opens the port with ``timeout=0`` and polls it in a tight loop until a packet is complete
    or its packet timeout passes. A short pyserial read timeout keeps that loop (and the SDK's own
    packet timeouts) unchanged while the thread sleeps in the kernel until bytes arrive: no core burnt,
    and no GIL held against the other threads of the process.
    """

    read_wait_s = 0.002

    def setupPort(self, cflag_baud):  # noqa: N802 (the SDK's name)
        ok = super().setupPort(cflag_baud)
        self.ser.timeout = self.read_wait_s
        return ok


@dataclass
class _SyncResult:
    data: dict[int, bytes] = field(default_factory=dict)
    errors: dict[int, int] = field(default_factory=dict)  # status error byte per id (non-zero only)
    failed: set[int] = field(default_factory=set)  # ids without a valid status packet


class SdkTransport:
    """The transport half of ``DynamixelJoints`` (a mixin): it needs the driver's ``name``, ``config``,
    ``stats``, its open ``_port`` with the ``_ph`` packet handler and ``_io`` lock, the ``_suspects`` of
    the last sync read, and ``_note_alert(dxl_id)`` for a status packet with the alert bit."""

    name: str
    config: DynamixelConfig
    stats: Counter[str]
    _port: PortHandler | None
    _ph: PacketHandler
    _io: threading.RLock
    _suspects: set[int]
    _note_alert: Callable[[int], None]

    def _require_port(self) -> PortHandler:
        if self._port is None:
            raise NotConnectedError(f"{self.name}: not connected")
        return self._port

    def _comm_error(self, result: int, what: str) -> DeviceError:
        if result == COMM_RX_TIMEOUT:
            self.stats["timeouts"] += 1
            return DeviceTimeout(f"{self.name}: no status packet for {what}")
        if result == COMM_RX_CORRUPT:
            self.stats["corrupt"] += 1
            return ProtocolError(f"{self.name}: corrupt status packet for {what}")
        self.stats["comm_errors"] += 1
        return DeviceError(f"{self.name}: {what}: {self._ph.getTxRxResult(result)}")

    def _status_error(self, dxl_id: int, error: int, what: str) -> None:
        if error & p2.ERRBIT_ALERT:
            self._note_alert(dxl_id)
        if error & 0x7F:
            self.stats["status_errors"] += 1
            raise DeviceError(f"{self.name}: servo {dxl_id} refused {what}: {p2.describe_error(error)}")

    def _txrx(
        self, what: str, dxl_id: int, fn: Callable, *args, complete: Callable[[tuple], bool] | None = None
    ) -> tuple:
        """A unicast SDK call with retries on lost/corrupt status (and on a reply that is not
        ``complete``); returns its result tuple."""
        port = self._require_port()
        last = 0
        for attempt in range(self.config.retries + 1):
            if attempt:
                self.stats["retries"] += 1
            with self._io:
                res = fn(port, dxl_id, *args)
            result, error = res[-2], res[-1]
            if result == COMM_SUCCESS and error & 0x7F == p2.ERR_CRC:
                self.stats["crc_rejected"] += 1  # the servo got our packet corrupted: send it again
                last = COMM_RX_CORRUPT
                continue
            if result == COMM_SUCCESS:
                self._status_error(dxl_id, error, what)
                if complete is None or complete(res):
                    return res
                self.stats["corrupt"] += 1
                last = COMM_RX_CORRUPT
                continue
            self._drain()
            last = result
        raise self._comm_error(last, f"{what} (servo {dxl_id})")

    def _write(self, dxl_id: int, addr: int, size: int, value: int, what: str) -> None:
        fn = {1: self._ph.write1ByteTxRx, 2: self._ph.write2ByteTxRx, 4: self._ph.write4ByteTxRx}[size]
        self._txrx(what, dxl_id, fn, addr, value & ((1 << (8 * size)) - 1))

    def _read(self, dxl_id: int, addr: int, size: int, what: str) -> int:
        # readTxRx, not read4ByteTxRx: the SDK read*ByteTxRx index the data of an error status (none) and crash
        data = self._txrx(what, dxl_id, self._ph.readTxRx, addr, size, complete=lambda res: len(res[0]) == size)[0]
        return int.from_bytes(bytes(data), "little")

    def _sync_read(self, addr: int, length: int, ids: list[int]) -> _SyncResult:
        """SYNC_READ of ``ids``: the data of every servo that answered, resent for the missing ones.

        The SDK reads the status packets in list order and drops packets of other ids while it waits,
        so one silent servo would hide every servo listed after it: servos that failed recently are
        listed last, and a retry lists the ones after the first failure before it.
        """
        port = self._require_port()
        out = _SyncResult()
        suspects = self._suspects & set(ids)
        todo = sorted(ids, key=lambda i: i in suspects)
        given_up: list[int] = []
        for attempt in range(self.config.retries + 1):
            if attempt:
                self.stats["retries"] += 1
            failed: list[int] = []
            with self._io:
                result = self._ph.syncReadTx(port, addr, length, todo, len(todo), False)
                if result != COMM_SUCCESS:
                    failed = list(todo)
                else:
                    for dxl_id in todo:
                        data, res, error = self._ph.readRx(port, dxl_id, length)
                        if res != COMM_SUCCESS or len(data) != length:
                            self._comm_error(res, "sync read")  # counts it
                            failed.append(dxl_id)
                            continue
                        if error & p2.ERRBIT_ALERT:
                            self._note_alert(dxl_id)
                        if error & 0x7F:
                            out.errors[dxl_id] = error
                            self.stats["status_errors"] += 1
                            continue
                        out.data[dxl_id] = bytes(data)
            if failed:
                self._drain()
            # a servo that was already silent last time gets one try per call, not a retry each
            given_up += [i for i in failed if i in suspects]
            failed = [i for i in failed if i not in suspects]
            todo = failed[1:] + failed[:1]
            if not todo:
                break
        out.failed = set(todo) | set(given_up)
        self._suspects = (self._suspects - set(ids)) | out.failed
        self.stats["sync_reads"] += 1
        return out

    def _drain(self) -> None:
        """After a lost or corrupt status: drop what still arrives until the line is quiet, so that a
        late status packet is never taken for the answer to the next request (no sequence numbers)."""
        port = self._port
        if port is None or port.ser is None:
            return
        old = port.ser.timeout
        try:
            port.ser.timeout = self.config.drain_quiet_s
            while port.ser.read(4096):
                self.stats["late_bytes_dropped"] += 1
        except Exception:  # noqa: BLE001 - pyserial errors surface on the next transfer
            pass
        finally:
            port.ser.timeout = old

    def _sync_write(self, addr: int, length: int, values: dict[int, bytes]) -> None:
        port = self._require_port()
        group = GroupSyncWrite(port, self._ph, addr, length)
        for dxl_id, data in values.items():
            group.addParam(dxl_id, list(data))
        with self._io:
            result = group.txPacket()
        if result != COMM_SUCCESS:
            raise self._comm_error(result, "sync write")
        self.stats["sync_writes"] += 1
