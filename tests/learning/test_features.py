"""Feature layout and fixed-limit scaling, checked by hand against the paper's Table I."""

import numpy as np
import pytest

from calibrationless.features import (
    AUTHORS_SCRIPT,
    FEATURE_NAMES,
    JOINT_NAMES,
    PAPER_TABLE_I,
    ScalingLimits,
    feature_vector,
    preset,
)

# Table I "Example" row, in the paper's order.
EXAMPLE = [479, 411, 429, 401, 99, 25, 503, 437, 477, 429, 80, 27, -10.0, 0.0, 0.0, -19.9, -19.9, 0.0, -0.1, -9.9, 10.1]


def test_names_follow_the_paper_order():
    assert len(FEATURE_NAMES) == 21
    assert FEATURE_NAMES[:6] == ("left_cx_px", "left_cy_px", "left_x_px", "left_y_px", "left_w_px", "left_h_px")
    assert FEATURE_NAMES[6] == "right_cx_px"
    assert FEATURE_NAMES[12:] == tuple(f"{j}_deg" for j in JOINT_NAMES)
    assert FEATURE_NAMES[18:] == ("torso_yaw_deg", "torso_roll_deg", "torso_pitch_deg")


def test_table_one_example_scaled_by_hand():
    s = PAPER_TABLE_I.scale_features(np.array(EXAMPLE))
    # image values: 2 v / size - 1
    assert s[0] == pytest.approx(2 * 479 / 640 - 1)  # 0.496875
    assert s[1] == pytest.approx(2 * 411 / 480 - 1)  # 0.7125
    assert s[4] == pytest.approx(2 * 99 / 640 - 1)
    assert s[11] == pytest.approx(2 * 27 / 480 - 1)
    # neck pitch -10 in [-25, 25] -> -0.4; eyes tilt -19.9 in [-20, 20] -> -0.995
    assert s[12] == pytest.approx(-0.4)
    assert s[15] == pytest.approx(-0.995)
    # version -19.9 in [-15, 15] lies outside: -1.3267, reported as extrapolation
    assert s[16] == pytest.approx(2 * (-19.9 + 15) / 30 - 1)
    assert PAPER_TABLE_I.extrapolation_mask(np.array(EXAMPLE)).tolist() == [True]
    # torso pitch 10.1 in [0, 50] -> -0.596
    assert s[20] == pytest.approx(-0.596)
    # targets: x 0.42 in [0.1, 0.6] -> 0.28
    t = PAPER_TABLE_I.scale_targets(np.array([0.42, 0.27, -0.12]))
    assert t[0] == pytest.approx(0.28)
    assert t[1] == pytest.approx(2 * (0.27 + 0.7) / 1.0 - 1)


def test_round_trip_and_dict():
    t = np.array([[0.3, -0.1, 0.05]])
    for lim in (PAPER_TABLE_I, AUTHORS_SCRIPT):
        np.testing.assert_allclose(lim.unscale_targets(lim.scale_targets(t)), t)
        assert ScalingLimits.from_dict(lim.to_dict()) == lim
    assert preset("authors") is AUTHORS_SCRIPT
    with pytest.raises(ValueError, match="unknown scaling preset"):
        preset("nope")


def test_bad_limits_and_missing_joints():
    with pytest.raises(ValueError, match="max <= min"):
        ScalingLimits("bad", (0.0,) * 21, (0.0,) * 21, (0, 0, 0), (1, 1, 1))
    with pytest.raises(ValueError, match="missing joints"):
        feature_vector((1,) * 6, (1,) * 6, {"neck_pitch": 0.0})
    v = feature_vector((1, 2, 3, 4, 5, 6), (7, 8, 9, 10, 11, 12), {j: float(i) for i, j in enumerate(JOINT_NAMES)})
    assert v.tolist() == list(range(1, 13)) + list(range(9))
