"""Input transforms: numpy only, shapes, and hand-checked values."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from calibrationless.features import AUTHORS_SCRIPT, FEATURE_NAMES, PAPER_TABLE_I
from calibrationless.transforms import INPUT_TRANSFORMS, apply_transform, get_transform

ROOT = Path(__file__).resolve().parents[2]


def _row(**values) -> np.ndarray:
    f = np.zeros(21)
    for k, v in values.items():
        f[FEATURE_NAMES.index(k)] = v
    return f


def test_scaled21_is_the_fixed_limit_scaling():
    rng = np.random.default_rng(0)
    f = rng.uniform(0, 400, (7, 21))
    np.testing.assert_array_equal(apply_transform("scaled21", f, PAPER_TABLE_I), PAPER_TABLE_I.scale_features(f))


@pytest.mark.parametrize("name", sorted(INPUT_TRANSFORMS))
def test_every_transform_gives_finite_rows(name):
    rng = np.random.default_rng(1)
    lo, hi = np.asarray(AUTHORS_SCRIPT.feature_min), np.asarray(AUTHORS_SCRIPT.feature_max)
    f = lo + (hi - lo) * rng.uniform(0, 1, (11, 21))
    out = INPUT_TRANSFORMS[name](f, AUTHORS_SCRIPT)
    assert out.dtype == np.float64 and out.ndim == 2 and out.shape[0] == 11 and np.all(np.isfinite(out))
    one = INPUT_TRANSFORMS[name](f[3], AUTHORS_SCRIPT)
    np.testing.assert_allclose(one, out[3:4])
    with pytest.raises(ValueError, match=r"\(N, 21\)"):
        INPUT_TRANSFORMS[name](f[:, :20], AUTHORS_SCRIPT)


def test_gaze_values_by_hand():
    f = _row(
        left_cx_px=480.0, left_cy_px=240.0, right_cx_px=400.0, right_cy_px=120.0,
        left_w_px=40.0, right_w_px=60.0, left_h_px=20.0, right_h_px=40.0,
        eyes_version_deg=12.5, torso_pitch_deg=25.0,
    )
    g = apply_transform("gaze", f, AUTHORS_SCRIPT)[0]
    # image offsets over the half image
    np.testing.assert_allclose(g[:4], [0.5, 0.0, 0.25, -0.5])
    # disparity in quarter half-images: (480 - 400) / 320 * 4 and (240 - 120) / 240 * 4
    np.testing.assert_allclose(g[4:6], [1.0, 2.0])
    # mean box size over a quarter half-image, minus 1: 50/80 - 1 and 30/60 - 1
    np.testing.assert_allclose(g[6:8], [50 / 80 - 1, 30 / 60 - 1])
    # joints scaled by the preset's limits: version 12.5 in (-25, 25) -> 0.5, torso pitch 25 in (0, 50) -> 0
    names = ["neck_pitch", "neck_roll", "neck_yaw", "eyes_tilt", "eyes_version", "eyes_vergence",
             "torso_yaw", "torso_roll", "torso_pitch"]
    joints = dict(zip(names, g[8:17], strict=True))
    assert joints["eyes_version"] == pytest.approx(0.5)
    assert joints["torso_pitch"] == pytest.approx(0.0)
    assert joints["neck_pitch"] == pytest.approx(0.6)  # 0 deg in (-40, 10)


def test_unknown_transform_is_named():
    with pytest.raises(ValueError, match="unknown input transform 'nope'"):
        get_transform("nope")


def test_transforms_module_does_not_import_torch():
    code = "import sys, calibrationless.transforms; sys.exit(1 if 'torch' in sys.modules else 0)"
    assert subprocess.run([sys.executable, "-c", code], cwd=ROOT).returncode == 0
