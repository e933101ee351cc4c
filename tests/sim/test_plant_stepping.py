"""ServoBank stepping: stretches of substeps equal single substeps, and the travel bound holds.

The world steps its servos in stretches (``step_n``) whenever no contact check can be due, and
relies on ``travel_bound`` to know when one can: both must agree with the plain substep model.
"""

from __future__ import annotations

import numpy as np
import pytest

from sim_devices.plant import ServoBank


def _bank() -> ServoBank:
    bank = ServoBank()
    bank.add_joint("a", 0.0, 30.0, 150.0, -60.0, 60.0)
    bank.add_joint("b", 10.0, 100.0, 600.0, -45.0, 45.0)
    bank.add_joint("c", -5.0, 150.0, 1500.0, -30.0, 30.0)
    for name, w in (("a", 0.012), ("b", 0.0035), ("c", 0.0)):
        bank.set_travel_weight(name, w)
    return bank


def _state(bank: ServoBank) -> list[tuple[float, float]]:
    return [(bank.joint_position_deg(n), bank.joint_velocity_deg_s(n)) for n in bank.joint_names()]


def test_step_n_is_n_single_steps():
    rng = np.random.default_rng(3)
    one, many = _bank(), _bank()
    for _ in range(60):
        for name in one.joint_names():
            target, speed = float(rng.uniform(-70, 70)), float(rng.uniform(1, 200))
            one.set_joint_target_deg(name, target, speed)
            many.set_joint_target_deg(name, target, speed)
        n = int(rng.integers(1, 20))
        travel_one = sum(one.step(0.002) for _ in range(n))
        travel_many = many.step_n(0.002, n)
        assert _state(one) == _state(many)
        assert travel_many == pytest.approx(travel_one, rel=1e-9, abs=1e-12)
        assert one.moving == many.moving


def test_travel_bound_is_an_upper_bound_of_the_path():
    rng = np.random.default_rng(5)
    bank = _bank()
    for _ in range(200):
        if rng.random() < 0.3:
            for name in bank.joint_names():
                bank.set_joint_target_deg(name, float(rng.uniform(-70, 70)), float(rng.uniform(1, 200)))
        if rng.random() < 0.1:
            bank.stop_joint(str(rng.choice(bank.joint_names())))
        n = int(rng.integers(1, 30))
        bound = bank.travel_bound(n * 0.002)
        assert bank.step_n(0.002, n) <= bound + 1e-12


def test_resting_joints_are_not_moving_and_travel_nothing():
    bank = _bank()
    assert not bank.moving and bank.travel_bound(1.0) == 0.0 and bank.step(0.002) == 0.0
    bank.set_joint_target_deg("a", 5.0)
    assert bank.moving
    while bank.moving:
        bank.step_n(0.002, 25)
    assert bank.joint_position_deg("a") == 5.0 and bank.joint_velocity_deg_s("a") == 0.0
    bank.set_joint_position_deg("b", 1.0)
    assert not bank.moving
