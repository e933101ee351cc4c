"""Placer-to-humanoid registration: the rigid fit, the hand-marker fit, the record in meta.json, errors."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controller.registration import (
    MarkerObservation,
    Registration,
    RegistrationError,
    fit_hand_marker,
    from_profile,
    marker_grid,
    marker_root_m,
    plan_marker_poses,
    registration_error,
    rigid_fit,
)
from drivers import description as kin


def _transform(rng: np.random.Generator) -> np.ndarray:
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    angle = rng.uniform(0.1, 2.0)
    t = np.eye(4)
    t[:3, :3] = np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * k @ k
    t[:3, 3] = rng.normal(size=3)
    return t


def test_rigid_fit_recovers_a_transform_and_refuses_degenerate_points():
    rng = np.random.default_rng(3)
    t = _transform(rng)
    a = rng.uniform(-0.2, 0.2, size=(8, 3))
    b = a @ t[:3, :3].T + t[:3, 3]
    np.testing.assert_allclose(rigid_fit(a, b), t, atol=1e-9)
    with pytest.raises(RegistrationError, match="at least 3 point pairs"):
        rigid_fit(a[:2], b[:2])
    line = np.outer(np.linspace(0, 1, 5), [1.0, 2.0, 3.0])
    with pytest.raises(RegistrationError, match="on a line"):
        rigid_fit(line, line)


class _ShiftedLocaliser:
    """Places each marker where a placer at ``root_T_base`` sees it, plus noise."""

    def __init__(self, root_T_base: np.ndarray, points_root: np.ndarray, noise_m: float) -> None:
        inv = kin.invert_transform(root_T_base)
        self.placer = points_root @ inv[:3, :3].T + inv[:3, 3]
        self.noise = np.random.default_rng(0).normal(0.0, noise_m, self.placer.shape)

    def predict(self, features: np.ndarray) -> np.ndarray:
        idx = np.asarray(features)[:, 0].astype(int)
        return self.placer[idx] + self.noise[idx]


def test_hand_marker_fit_finds_the_base_that_relates_the_placer_frame_to_the_nominal_arm():
    poses = plan_marker_poses()
    assert len(poses) >= 6  # enough of the grid is within the nominal arm's reach
    root = np.stack([marker_root_m(p) for p in poses])
    true_base = kin.NOMINAL_LAYOUT.root_T_katana_base() @ kin.translation(0.004, -0.003, 0.002) @ kin.rot_z(0.02)
    obs = [MarkerObservation(np.array([float(i)] + [0.0] * 20), p) for i, p in enumerate(poses)]
    reg = fit_hand_marker(_ShiftedLocaliser(true_base, root, 0.0), obs)
    assert reg.method == "hand-marker" and reg.details["poses"] == len(poses)
    mm, deg = registration_error(reg.root_T_placer_base, true_base)
    assert mm < 1e-6 and deg < 1e-6
    # the localiser's noise leaves a residual and a small error
    noisy = fit_hand_marker(_ShiftedLocaliser(true_base, root, 0.002), obs)
    mm, deg = registration_error(noisy.root_T_placer_base, true_base)
    assert 0.0 < mm < 4.0 and noisy.details["residual_rms_mm"] > 0.5
    with pytest.raises(RegistrationError, match="at least 3 marker poses"):
        fit_hand_marker(_ShiftedLocaliser(true_base, root, 0.0), obs[:2])


def test_a_registration_round_trips_through_meta_and_bad_records_are_named():
    base = kin.NOMINAL_LAYOUT.root_T_katana_base()
    reg = from_profile(base)
    back = Registration.from_meta(reg.to_meta())
    assert back.method == "profile" and back.details["source"] == "profile [placer_base]"
    np.testing.assert_allclose(back.root_T_placer_base, base)
    np.testing.assert_allclose(reg.to_root(np.zeros((1, 3))), base[:3, 3][None])
    with pytest.raises(RegistrationError, match="meta.json: registration method must be one of"):
        Registration.from_meta({"method": "guess", "root_T_placer_base": base.tolist()})
    with pytest.raises(RegistrationError, match="not a rigid transform"):
        Registration.from_meta({"method": "profile", "root_T_placer_base": (2 * base).tolist()})
    with pytest.raises(RegistrationError, match="needs 'method' and 'root_T_placer_base'"):
        Registration.from_meta({"method": "profile"})


def test_registration_error_is_zero_for_the_same_base_and_grows_with_a_shift_and_a_turn():
    base = kin.NOMINAL_LAYOUT.root_T_katana_base()
    assert registration_error(base, base) == pytest.approx((0.0, 0.0), abs=1e-9)
    mm, deg = registration_error(kin.translation(0.005, 0.0, 0.0) @ base, base)
    assert mm == pytest.approx(5.0) and deg == pytest.approx(0.0, abs=1e-6)
    mm, deg = registration_error(base @ kin.rot_z(math.radians(1.0)), base)
    assert deg == pytest.approx(1.0) and mm > 1.0
    assert marker_grid(2).shape == (8, 3)
