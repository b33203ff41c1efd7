"""Time series (:mod:`mocanet_anim.timeseries`): the one resample, reading at fractional frames, np.interp per channel."""

from __future__ import annotations

import numpy as np
import pytest

from mocanet_anim import timeseries as ts


def _former_resample(seq, src_fps, fps):
    """``train/data.py``'s resample as it was before it moved here (the outputs must not change)."""
    if abs(src_fps - fps) < 1e-6:
        return seq
    T = seq.shape[0]
    t = np.arange(0.0, (T - 1) / src_fps + 1e-9, 1.0 / fps) * src_fps
    i0 = np.clip(np.floor(t).astype(int), 0, T - 1)
    i1 = np.minimum(i0 + 1, T - 1)
    w = (t - i0).reshape((-1,) + (1,) * (seq.ndim - 1))
    return (1 - w) * seq[i0] + w * seq[i1]


@pytest.mark.parametrize(("src_fps", "fps"), [(30.0, 24.0), (24.0, 30.0), (29.97, 30.0), (60.0, 25.0), (5.0, 30.0)])
@pytest.mark.parametrize("shape", [(37,), (41, 15, 2), (12, 3, 4)])
def test_resample_is_bit_for_bit_the_former_one(src_fps, fps, shape):
    seq = np.random.default_rng(0).normal(size=shape).astype(np.float32)
    out = ts.resample(seq, src_fps, fps)
    np.testing.assert_array_equal(out, _former_resample(seq, src_fps, fps))
    assert out.dtype == _former_resample(seq, src_fps, fps).dtype


def test_resample_keeps_the_duration_and_the_samples_on_the_grid():
    t_src = np.arange(31) / 30.0  # 1 s at 30 fps
    seq = np.stack([3.0 * t_src + 1.0, -t_src], axis=-1)  # linear in time: resampling is exact
    out = ts.resample(seq, 30.0, 24.0)
    assert out.shape == (25, 2)  # k / 24 for k = 0..24 covers the second
    t = np.arange(25) / 24.0
    np.testing.assert_allclose(out[:, 0], 3.0 * t + 1.0, atol=1e-12)
    np.testing.assert_allclose(out[:, 1], -t, atol=1e-12)


def test_resample_at_the_same_rate_returns_the_input_itself():
    seq = np.zeros((5, 2))
    assert ts.resample(seq, 30.0, 30.0 + 1e-7) is seq


def test_sample_frames_interpolates_and_holds_the_ends():
    seq = np.array([[0.0], [10.0], [20.0]])
    out = ts.sample_frames(seq, np.array([0.0, 0.25, 1.5, 2.0, 3.5]))
    np.testing.assert_allclose(out[:, 0], [0.0, 2.5, 15.0, 20.0, 20.0])
    # before the first frame: extrapolated unless clamped
    assert ts.sample_frames(seq, np.array([-0.5]))[0, 0] == pytest.approx(-5.0)
    assert ts.sample_frames(seq, np.array([-0.5]), clamp=True)[0, 0] == 0.0


def test_interp_times_is_numpy_interp_per_channel():
    rng = np.random.default_rng(1)
    t_in = np.sort(rng.uniform(0, 2, size=20))
    values = rng.normal(size=(20, 4))
    t_out = np.linspace(-0.5, 2.5, 33)
    out = ts.interp_times(t_out, t_in, values)
    assert out.shape == (33, 4)
    for c in range(4):
        np.testing.assert_array_equal(out[:, c], np.interp(t_out, t_in, values[:, c]))


@pytest.mark.parametrize(
    ("n", "src", "fps", "expected"),
    [(31, 30.0, 24.0, 25), (31, 30.0, 60.0, 61), (2, 30.0, 10.0, 1), (1, 30.0, 24.0, 1)],
)
def test_grid_frames(n, src, fps, expected):
    assert ts.grid_frames(n, src, fps) == expected


def test_reference_height_is_the_one_the_training_data_uses():
    from mocanet_anim.train import data

    assert ts.REFERENCE_HEIGHT == 1.37
    assert data.REFERENCE_HEIGHT is ts.REFERENCE_HEIGHT and data.resample is ts.resample
