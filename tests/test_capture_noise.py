"""Noise model of a capture (warpgait.capture.noise) and the noise-adaptive filter (warpgait.capture.denoise)."""

import numpy as np
import pytest

from warpgait.capture.clean import clean
from warpgait.capture.denoise import robust_wiener_smooth, wiener_smooth
from warpgait.capture.kinect import JOINTS, TRACKED
from warpgait.capture.motion import lowpass
from warpgait.capture.noise import landmark_noise, noise_shape, segment_length
from warpgait.capture.recording import Capture


def _walk(F=300, fps=30.0, sigma=None, seed=0, speed=1.2):
    """Landmarks of a rigid 'skeleton' gliding forward with a 1 Hz sway, plus white noise of per-joint SD."""
    rng = np.random.default_rng(seed)
    t = np.arange(F) / fps
    offsets = rng.uniform(-0.3, 0.3, (len(JOINTS), 3))
    base = np.stack([0.05 * np.sin(2 * np.pi * t), 0.9 + 0.02 * np.sin(4 * np.pi * t), speed * t], axis=1)
    P = base[:, None, :] + offsets[None]
    sigma = np.full(len(JOINTS), 0.015) if sigma is None else sigma
    P = P + rng.normal(size=P.shape) * sigma[None, :, None]
    return Capture(t, P, np.full((F, len(JOINTS)), TRACKED, np.int8), "character", source="test"), offsets


def test_noise_shape_is_white_without_resampling_and_exact_after_it():
    cap, _ = _walk()
    np.testing.assert_array_equal(noise_shape(cap), 1.0)
    res = clean(cap)  # 30 Hz → 24 Hz by linear interpolation
    shape = noise_shape(res)
    # Monte Carlo: DCT variance of interpolated unit white noise
    from scipy.fft import dct

    rng = np.random.default_rng(1)
    sims = []
    for _ in range(400):
        x = rng.normal(size=len(res.source_time))
        sims.append(dct(np.interp(res.time, res.source_time, x), norm="ortho") ** 2)
    mc = np.mean(sims, axis=0)
    k = np.arange(len(shape))
    for lo, hi in ((0, 20), (60, 100), (150, len(shape))):  # low, mid and high bands
        assert abs(shape[(k >= lo) & (k < hi)].mean() / mc[(k >= lo) & (k < hi)].mean() - 1) < 0.05
    assert shape[:20].mean() > 1.3 * shape[150:].mean()  # interpolation removes more noise at high frequency


@pytest.mark.parametrize("resample", [False, True])
def test_landmark_noise_reads_each_joints_level(resample):
    sigma = np.full(len(JOINTS), 0.015)
    feet = [JOINTS.index(j) for j in ("AnkleLeft", "AnkleRight", "FootLeft", "FootRight")]
    sigma[feet] = 0.03
    cap, _ = _walk(F=480, sigma=sigma, seed=2)
    est = landmark_noise(clean(cap) if resample else cap)
    np.testing.assert_allclose(est, sigma, rtol=0.2)
    assert est[feet].min() > 1.5 * np.delete(est, feet).max()


def test_segment_length_removes_the_noise_bias():
    cap, _ = _walk(F=600, sigma=np.zeros(len(JOINTS)), seed=3)
    a, b = JOINTS.index("WristLeft"), JOINTS.index("HandLeft")
    short = np.array([0.06, 0.0, 0.05])  # a hand-sized segment, 7.8 cm
    cap.positions[:, b] = cap.positions[:, a] + short
    cap.positions += np.random.default_rng(4).normal(size=cap.positions.shape) * 0.015
    true = float(np.linalg.norm(short))
    length, d = segment_length(cap, "WristLeft", "HandLeft")
    assert np.median(d) - true > 0.004  # the plain median reads long by ≈ s²/L (s² = 2 × 0.015² per axis)
    assert abs(length - true) < 0.002


def test_wiener_smooth_keeps_movement_and_drops_noise():
    fs = 24.0
    t = np.arange(240) / fs
    rng = np.random.default_rng(5)
    movement = 0.5 * np.sin(2 * np.pi * 0.9 * t) + 0.15 * np.sin(2 * np.pi * 1.8 * t + 1.0)  # a joint angle
    errs, plain, noise_only, plain_noise = [], [], [], []
    for _ in range(10):
        n = rng.normal(size=len(t)) * 0.15
        errs.append(np.sqrt(np.mean((wiener_smooth(movement + n, fs) - movement) ** 2)))
        plain.append(np.sqrt(np.mean((lowpass(movement + n, fs, 2.0) - movement) ** 2)))
        noise_only.append(np.sqrt(np.mean((wiener_smooth(0.3 + n, fs) - 0.3) ** 2)))
        plain_noise.append(np.sqrt(np.mean((lowpass(0.3 + n, fs, 2.0) - 0.3) ** 2)))
    assert np.mean(errs) < 0.8 * np.mean(plain)  # strong movement: kept; noise between its harmonics: gone
    assert np.mean(noise_only) < 0.3 * np.mean(plain_noise)  # nothing to see: the mean, not a 2 Hz wiggle
    # IK frames in the wrong solution (a straight limb twisted by 180°) do not move the result
    x = 0.3 + rng.normal(size=len(t)) * 0.15
    x[[20, 60, 100, 140, 180]] += np.pi
    assert np.abs(robust_wiener_smooth(x, fs) - 0.3).max() < 0.05
    assert np.abs(wiener_smooth(x, fs) - 0.3).max() > 0.1
