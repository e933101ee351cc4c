"""The serial side every emulated serial device shares: a pty, its service thread, the wire's bit errors.

A device on a serial line (the Katana controller, a Dynamixel chain) is a pseudo-terminal whose
slave end the driver opens. A thread gathers the host's bytes into request frames and answers them;
between requests the device moves on with its clock (a listener on lockstep clocks, else the thread).
"""

from __future__ import annotations

import os
import random
import select
import threading
import time
import tty

from drivers.base import Clock
from sim_devices.service_thread import Served, ServiceThread


class PtyDevice(Served):
    """Lifecycle (``start``/``close``/context manager, ``port``) and the read loop of a pty device.

    A subclass calls this ``__init__`` first, sets ``counters`` (with ``corrupted_bytes``), calls
    :meth:`_listen` once its state is complete, and provides ``_update(t)``, ``_on_tick(t)`` and
    ``_answer_frames``. ``faults`` has ``seed`` and ``corrupt_byte_rate``."""

    thread_name = "pty-device"
    counters: dict[str, int]
    _last_t: float  # clock time of the last update

    def __init__(self, plant, clock: Clock, faults, baudrate: int, step_plant: bool) -> None:
        self.faults = faults
        self._plant = plant
        self._clock = clock
        self._step_plant = step_plant
        self._rng = random.Random(faults.seed)
        self._lock = threading.RLock()
        self._byte_time_s = 10.0 / baudrate  # 8N1: ten bits a byte
        self._master: int | None = None
        self._slave: int | None = None
        self._service = ServiceThread(self._serve, self.thread_name)
        self._closed = False
        self._busy = False  # the service thread holds unhandled bytes
        self._has_listener = hasattr(clock, "add_listener")

    def _listen(self) -> None:
        """Move on with a lockstep clock's ticks (else the service thread updates between requests)."""
        if self._has_listener:
            self._clock.add_listener(self._on_tick)

    # ------------------------------------------------------------ lifecycle

    @property
    def port(self) -> str:
        if self._slave is None:
            raise RuntimeError(f"{type(self).__name__} not started")
        return os.ttyname(self._slave)

    def start(self):
        if not self._service.started:
            self._master, self._slave = os.openpty()
            tty.setraw(self._slave)
            self._service.start()
        return self

    def close(self) -> None:
        self._closed = True
        self._service.stop()
        for fd in (self._master, self._slave):
            if fd is not None:
                try:
                    os.close(fd)
                except OSError:
                    pass
        self._master = self._slave = None

    # ------------------------------------------------------------ the wire

    def _on_tick(self, t: float) -> None:
        raise NotImplementedError

    def _update(self, t: float) -> None:
        raise NotImplementedError

    def _advance_plant(self, t: float) -> float:
        """The time since the last update (0 when there is none), the plant stepped over it when this
        device steps the plant."""
        dt = t - self._last_t
        if dt <= 0:
            return 0.0
        self._last_t = t
        if self._step_plant and hasattr(self._plant, "step"):
            self._plant.step(dt)
        return dt

    def _answer_frames(self, buf: bytearray, first_t: float) -> float:
        """Answer every whole request at the start of ``buf`` (removing it) whose first byte came at
        ``first_t``; return when the next one started."""
        raise NotImplementedError

    def _partial_timeout_s(self) -> float:
        """How long a started frame may wait for its next byte before it is dropped."""
        return 0.05

    def _drop_partial(self, buf: bytearray) -> None:
        buf.clear()  # a partial frame that will never complete

    def _corrupt(self, data: bytes) -> bytes:
        rate = self.faults.corrupt_byte_rate
        if rate <= 0:
            return data
        out = bytearray(data)
        for k in range(len(out)):
            if self._rng.random() < rate:
                out[k] ^= 1 << self._rng.randrange(8)
                self.counters["corrupted_bytes"] += 1
        return bytes(out)

    def _serve(self) -> None:
        buf = bytearray()
        first_t = last_t = 0.0
        master = self._master
        while not self._service.stopping:
            try:
                ready, _, _ = select.select([master], [], [], 0.01)
            except (OSError, ValueError):
                return
            now = time.monotonic()
            if ready:
                try:
                    data = os.read(master, 4096)
                except OSError:
                    time.sleep(0.01)  # no slave open at the moment
                    continue
                if not buf:
                    first_t = now
                self._busy = True
                buf += self._corrupt(data)
                last_t = now
            elif buf and now - last_t > self._partial_timeout_s():
                self._drop_partial(buf)
            if not ready and not self._has_listener:
                with self._lock:
                    self._update(self._clock.now())
            if buf:
                first_t = self._answer_frames(buf, first_t)
            self._busy = bool(buf)
