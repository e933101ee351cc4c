"""Denavit-Hartenberg chains as iKin writes them: one link is ``Rz(q + offset) Tz(d) Tx(a) Rx(alpha)``
and a chain is ``H0 * prod(H_i)``; frames of one configuration (``chain_frames``) or of many at once
(``DHChain``). Radians inside, limits of a link in degrees.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class DHLink:
    """One iKin link: ``Rz(q + offset) Tz(d) Tx(a) Rx(alpha)``; limits are of q in degrees."""

    a_m: float
    d_m: float
    alpha_rad: float
    offset_rad: float
    min_deg: float = -180.0
    max_deg: float = 180.0


def dh_transform(link: DHLink, q_rad: float) -> np.ndarray:
    """The (4,4) transform of one link at joint angle ``q_rad`` (iKin's matrix)."""
    th = q_rad + link.offset_rad
    ct, st = math.cos(th), math.sin(th)
    ca, sa = math.cos(link.alpha_rad), math.sin(link.alpha_rad)
    return np.array(
        [
            [ct, -st * ca, st * sa, link.a_m * ct],
            [st, ct * ca, -ct * sa, link.a_m * st],
            [0.0, sa, ca, link.d_m],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )


def dh_fixed_part(link: DHLink) -> np.ndarray:
    """``Tz(d) Tx(a) Rx(alpha)``: the part of a link after its joint rotation (for URDF authoring)."""
    ca, sa = math.cos(link.alpha_rad), math.sin(link.alpha_rad)
    return np.array(
        [
            [1.0, 0.0, 0.0, link.a_m],
            [0.0, ca, -sa, 0.0],
            [0.0, sa, ca, link.d_m],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )


def chain_frames(h0: np.ndarray, links: Sequence[DHLink], q_rad: Sequence[float]) -> list[np.ndarray]:
    """Frames ``[H0, H0 H1, ..., H0 H1 .. Hn]`` of a DH chain (n + 1 frames)."""
    frames = [np.array(h0, dtype=float)]
    t = frames[0]
    for link, q in zip(links, q_rad, strict=True):
        t = t @ dh_transform(link, q)
        frames.append(t)
    return frames


class DHChain:
    """A DH chain ``H0 * prod(H_i)`` evaluated for many configurations at once."""

    def __init__(self, h0: np.ndarray, links: Sequence[DHLink]) -> None:
        self.h0 = np.asarray(h0, dtype=float)
        self.n_links = len(links)
        self._a = np.array([lk.a_m for lk in links])
        self._d = np.array([lk.d_m for lk in links])
        self._ca = np.cos([lk.alpha_rad for lk in links])
        self._sa = np.sin([lk.alpha_rad for lk in links])
        self._offset = np.array([lk.offset_rad for lk in links])

    def link_matrices(self, q_rad: np.ndarray) -> np.ndarray:
        """(N, L, 4, 4) link transforms for joint angles (N, L)."""
        th = q_rad + self._offset
        ct, st = np.cos(th), np.sin(th)
        m = np.zeros(th.shape + (4, 4))
        m[..., 0, 0] = ct
        m[..., 0, 1] = -st * self._ca
        m[..., 0, 2] = st * self._sa
        m[..., 0, 3] = self._a * ct
        m[..., 1, 0] = st
        m[..., 1, 1] = ct * self._ca
        m[..., 1, 2] = -ct * self._sa
        m[..., 1, 3] = self._a * st
        m[..., 2, 1] = self._sa
        m[..., 2, 2] = self._ca
        m[..., 2, 3] = self._d
        m[..., 3, 3] = 1.0
        return m

    def frames(self, q_rad: np.ndarray) -> np.ndarray:
        """(N, L+1, 4, 4): ``[H0, H0 H1, ..., H0 H1 .. HL]`` for joint angles (N, L)."""
        q = np.atleast_2d(q_rad)
        links = self.link_matrices(q)
        out = np.empty((q.shape[0], self.n_links + 1, 4, 4))
        out[:, 0] = self.h0
        for k in range(self.n_links):
            out[:, k + 1] = out[:, k] @ links[:, k]
        return out
