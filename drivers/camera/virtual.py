"""In-process video device nodes: a camera published under a name, opened by that name.

This is to cameras what python-can's ``virtual`` interface is to CAN: a producer in the same
process (a frame grabber fed by another component, a recorded stream, a rendered scene) registers
a ``Camera`` under a node name such as ``"vcam0"``, and a profile opens it with
``type = "virtual"``, ``node = "vcam0"``, exactly as it would open ``/dev/video0``. The driver side
never learns who produces the frames.
"""

from __future__ import annotations

import threading

from drivers.base import DeviceError
from drivers.camera.base import Camera

_lock = threading.Lock()
_nodes: dict[str, Camera] = {}


def register_node(node: str, camera: Camera) -> None:
    """Publish ``camera`` under ``node``; a name can hold one camera at a time."""
    if not node:
        raise ValueError("a video node needs a non-empty name")
    with _lock:
        if node in _nodes and _nodes[node] is not camera:
            raise DeviceError(f"video node {node!r} is already registered")
        _nodes[node] = camera


def unregister_node(node: str) -> None:
    with _lock:
        _nodes.pop(node, None)


def open_node(node: str) -> Camera:
    """The camera registered under ``node``; ``DeviceError`` naming the known nodes otherwise."""
    with _lock:
        try:
            return _nodes[node]
        except KeyError:
            known = ", ".join(sorted(_nodes)) or "none"
            raise DeviceError(f"no video node {node!r} (registered: {known})") from None


def registered_nodes() -> tuple[str, ...]:
    with _lock:
        return tuple(sorted(_nodes))
