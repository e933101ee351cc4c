"""A printed checkerboard on a stiff plate: the target a lab shows its cameras to calibrate them.

The board frame has its origin at the first inner corner, x along the columns of inner corners,
y along the rows, z out of the printed face (toward the camera that sees it). Black squares are
thin boxes just above the white plate, so both renderers draw crisp edges without a texture file.
"""

from __future__ import annotations

from dataclasses import dataclass

BOARD_WHITE = (0.96, 0.96, 0.94, 1.0)
BOARD_BLACK = (0.04, 0.04, 0.05, 1.0)


@dataclass(frozen=True)
class BoardModel:
    """``inner_cols`` x ``inner_rows`` inner corners of squares ``square_m``, a white margin around."""

    inner_cols: int = 9
    inner_rows: int = 6
    square_m: float = 0.025
    margin_m: float = 0.02
    thickness_m: float = 0.004

    def validate(self) -> None:
        if self.inner_cols < 2 or self.inner_rows < 2:
            raise ValueError(f"board: at least 2x2 inner corners, got {self.inner_cols}x{self.inner_rows}")
        if not (self.square_m > 0 and self.margin_m >= 0 and self.thickness_m > 0):
            raise ValueError("board: square_m, thickness_m must be > 0 and margin_m >= 0")


def checkerboard_urdf(board: BoardModel | None = None) -> str:
    """The board as a one-link URDF (visual shapes only: it takes no part in contact checks)."""
    board = board or BoardModel()
    board.validate()
    s, m, t = board.square_m, board.margin_m, board.thickness_m
    cols, rows = board.inner_cols + 1, board.inner_rows + 1  # squares
    # squares span [-s, cols*s - s] in x (the first inner corner is the origin)
    x0, y0 = -s, -s
    width, height = cols * s + 2 * m, rows * s + 2 * m
    cx, cy = x0 + cols * s / 2, y0 + rows * s / 2
    white = " ".join(repr(c) for c in BOARD_WHITE)
    black = " ".join(repr(c) for c in BOARD_BLACK)
    out = [
        '<?xml version="1.0"?>',
        '<robot name="checkerboard">',
        '  <link name="board">',
        '    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.2"/>'
        '<inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>',
        f'    <visual><origin xyz="{cx!r} {cy!r} {-t / 2!r}" rpy="0 0 0"/><geometry><box size="{width!r} {height!r} '
        f'{t!r}"/></geometry><material name="white"><color rgba="{white}"/></material></visual>',
    ]
    film = 0.0004
    for i in range(cols):
        for j in range(rows):
            if (i + j) % 2:
                continue
            x, y = x0 + (i + 0.5) * s, y0 + (j + 0.5) * s
            out.append(
                f'    <visual><origin xyz="{x!r} {y!r} {film / 2!r}" rpy="0 0 0"/><geometry><box size="{s!r} {s!r} '
                f'{film!r}"/></geometry><material name="black"><color rgba="{black}"/></material></visual>'
            )
    out += ["  </link>", "</robot>", ""]
    return "\n".join(out)
