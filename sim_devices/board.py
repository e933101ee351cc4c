"""A calibration checkerboard put into the simulated world, as a person holds one in front of the robot.

``SimBoard`` loads the board model into a ``World``'s pybullet client and places it at poses in the
humanoid's root frame; the cameras then render it like any other body. It is only a visual body
(the world's contact checks never include it), and ``remove()`` takes it away again.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
import pybullet as p

from drivers import description as kin
from sim_devices.models.board import BoardModel, checkerboard_urdf


class SimBoard:
    """The board in ``world``; ``place_root(root_T_board)`` moves it (board frame: see the model)."""

    def __init__(self, world, board: BoardModel | None = None) -> None:
        self.world = world
        self.board = board = board or BoardModel()
        with tempfile.TemporaryDirectory(prefix="board-urdf-") as tmp:
            path = Path(tmp) / "checkerboard.urdf"
            path.write_text(checkerboard_urdf(board), encoding="utf-8")
            with world.lock:
                self.body = world.client.loadURDF(str(path), [0.0, 0.0, -5.0], [0, 0, 0, 1], useFixedBase=True)

    def place_root(self, root_T_board: np.ndarray) -> None:
        world_T_board = self.world.world_T_root @ np.asarray(root_T_board, dtype=float)
        r, pch, y = kin.matrix_to_rpy(world_T_board)
        with self.world.lock:
            self.world.client.resetBasePositionAndOrientation(
                self.body, [float(v) for v in world_T_board[:3, 3]], p.getQuaternionFromEuler([r, pch, y])
            )

    def hide(self) -> None:
        """Out of every camera's view (below the floor)."""
        self.place_root(kin.translation(0.0, 0.0, -5.0))

    def remove(self) -> None:
        with self.world.lock:
            self.world.client.removeBody(self.body)
