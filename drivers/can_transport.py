"""Protocol-free helpers over python-can shared by CAN clients and the emulated boards.

Nothing here knows a message layout: a cheaper frame copy for in-process buses and a quick check for
an empty receive queue.
"""

from __future__ import annotations

import queue

import can


def nothing_waiting(bus: can.BusABC) -> bool:
    """True when ``bus`` is a virtual bus with an empty receive queue.

    A shortcut only: in lockstep the bus is drained on every clock tick, and most ticks find
    nothing; skipping python-can's ``recv`` round trip then saves most of the per-tick cost.
    """
    q = getattr(bus, "queue", None)
    return isinstance(q, queue.Queue) and q.empty()


class CanFrame(can.Message):
    """A ``can.Message`` whose copy is a flat copy of its fields (the data bytes copied).

    In-process interfaces (python-can's ``virtual`` bus) deep-copy every frame for every receiver;
    ``copy.deepcopy``'s generic path through ``Message.__deepcopy__`` and the data bytearray costs
    ten times more than the frame itself. The copy is a plain ``can.Message`` equal to the
    original; on other interfaces the class is just a ``can.Message``.
    """

    __slots__ = ()

    def __deepcopy__(self, memo: dict | None) -> can.Message:
        new = can.Message.__new__(can.Message)
        new.timestamp = self.timestamp
        new.arbitration_id = self.arbitration_id
        new.is_extended_id = self.is_extended_id
        new.is_remote_frame = self.is_remote_frame
        new.is_error_frame = self.is_error_frame
        new.channel = self.channel
        new.dlc = self.dlc
        new.data = bytearray(self.data)
        new.is_fd = self.is_fd
        new.is_rx = self.is_rx
        new.bitrate_switch = self.bitrate_switch
        new.error_state_indicator = self.error_state_indicator
        return new
