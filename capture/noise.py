"""Measurement noise of a capture: its level per landmark, its spectrum, and the bias it puts on lengths.

A Kinect skeleton's landmarks jitter from frame to frame, independently per frame and per joint to a good
approximation, and more at the ankles and feet. Human walking has little power above about 6 Hz (Winter,
*Biomechanics and Motor Control of Human Movement*, ch. 2), so the spectrum of a landmark's trajectory above
``band`` Hz is noise, and its level there measures the noise of every frame.

The spectrum used is the orthonormal DCT-II of a uniformly sampled signal (coefficient k at k·fs/(2F) Hz), i.e.
the Fourier series of its even extension, which has no jump at the ends. White noise of variance σ² has
variance σ² in every coefficient. After :func:`warpgait.capture.clean.clean` has resampled a capture by linear
interpolation (30 Hz Kinect frames onto the report's 1/24 s grid) the noise is no longer white: interpolation
averages neighbouring frames, which removes more noise at high frequencies than at low ones (and less variance
at the frames that fall between two source frames). :func:`noise_shape` gives the exact variance per DCT
coefficient of unit white noise at the source frames carried through that interpolation, so that the level read
above ``band`` can be carried down to the movement band. Landmark noise levels are the per-axis standard
deviation per source frame; :func:`frame_noise_variance` turns them into the mean per-frame variance of the
resampled capture.

Measured lengths: the distance between two noisy points is biased long (the noise perpendicular to the segment
only adds length). For a segment of length L and per-axis noise variance s² of the difference vector, the
median distance is ≈ L + s²/L, so :func:`segment_length` returns √(median² − 2 s²).
"""

from __future__ import annotations

import numpy as np
from scipy.fft import dct
from scipy.stats import chi2

from .recording import Capture, CaptureError

#: Hz above which human walking kinematics are taken to be noise
MOVEMENT_BAND_HZ = 6.0
_CHI2_1_MEDIAN = float(chi2.ppf(0.5, 1))


def sample_rate(capture: Capture) -> float:
    """Samples per second of a uniformly sampled capture [Hz]; :class:`CaptureError` if it is not uniform."""
    dt = np.diff(capture.time)
    if len(dt) == 0 or not np.all(dt > 0):
        raise CaptureError(f"{capture.source}: need increasing times to measure noise")
    med = float(np.median(dt))
    if np.max(np.abs(dt - med)) > 0.01 * med:
        raise CaptureError(f"{capture.source}: frames are not uniformly spaced (clean() resamples them)")
    return 1.0 / med


def _interpolation_weights(source_time: np.ndarray, time: np.ndarray) -> tuple:
    """(lo, hi, u): each of ``time`` is (1 − u)·source[lo] + u·source[hi] under ``np.interp``."""
    S = len(source_time)
    hi = np.clip(np.searchsorted(source_time, time, side="right"), 1, S - 1)
    lo = hi - 1
    u = np.clip((time - source_time[lo]) / (source_time[hi] - source_time[lo]), 0.0, 1.0)
    return lo, hi, u


def interpolation_matrix(source_time: np.ndarray, time: np.ndarray) -> np.ndarray:
    """(F, S) matrix of linear interpolation (``np.interp``) from samples at ``source_time`` to ``time``."""
    lo, hi, u = _interpolation_weights(source_time, time)
    A = np.zeros((len(time), len(source_time)))
    A[np.arange(len(time)), lo] = 1.0 - u
    A[np.arange(len(time)), hi] += u
    return A


def noise_shape(capture: Capture, window: int = 1024) -> np.ndarray:
    """(F,) variance of each orthonormal DCT-II coefficient of the capture's noise per unit variance of white
    noise at its source frames: all ones unless :func:`~warpgait.capture.clean.clean` resampled it
    (``capture.source_time``). Exact for captures up to ``window`` frames; longer ones use the first ``window``
    frames' spectrum (the resampling pattern repeats), read at their own frequencies."""
    F = capture.num_frames
    if capture.source_time is None:
        return np.ones(F)
    time = np.asarray(capture.time, float)
    source = np.asarray(capture.source_time, float)
    n = min(F, window)
    keep = source <= time[n - 1] + 2.0 * float(np.median(np.diff(source)))
    DA = dct(interpolation_matrix(source[keep], time[:n]), axis=0, norm="ortho")
    shape = np.maximum(np.sum(DA ** 2, axis=1), 1e-6)
    if n == F:
        return shape
    return np.interp(np.arange(F) / F, np.arange(n) / n, shape)


def frequencies(n: int, fs: float) -> np.ndarray:
    """(n,) frequency [Hz] of each DCT-II coefficient of ``n`` samples at ``fs`` Hz."""
    return np.arange(n) * fs / (2.0 * n)


def white_noise_variance(x: np.ndarray, fs: float, shape: np.ndarray | None = None,
                         band: float = MOVEMENT_BAND_HZ) -> float:
    """Variance per source sample of the white noise in signal(s) ``x`` (F,) or (F, k) (all columns pooled),
    read from the DCT coefficients above ``band`` Hz (median, so a few coefficients of movement there do not
    matter); NaN frames are dropped. ``shape``: :func:`noise_shape` (None: white)."""
    x = np.asarray(x, float)
    x = x.reshape(len(x), -1)
    ok = np.all(np.isfinite(x), axis=1)
    if shape is None or not ok.all():
        shape = np.ones(int(ok.sum()))  # gaps break the resampling map; treat what is left as white
    x = x[ok]
    F = len(x)
    hi = frequencies(F, fs) >= band
    if hi.sum() < 8:
        raise CaptureError(f"{F} samples at {fs:.1f} Hz leave fewer than 8 coefficients above {band} Hz to "
                           "measure noise")
    t = np.arange(F)
    detrended = x - np.polyval(np.polyfit(t, x, 1), t[:, None]) if F > 2 else x - x.mean(0)
    c = dct(detrended, axis=0, norm="ortho")
    return float(np.median((c[hi] ** 2 / shape[hi, None]).ravel()) / _CHI2_1_MEDIAN)


def landmark_noise(capture: Capture, band: float = MOVEMENT_BAND_HZ) -> np.ndarray:
    """(J,) per-axis noise standard deviation of each landmark per source frame [capture units]; NaN for a
    landmark seen in too few frames."""
    fs = sample_rate(capture)
    shape = noise_shape(capture)
    out = np.full(len(capture.joint_names), np.nan)
    for j in range(len(capture.joint_names)):
        try:
            out[j] = np.sqrt(white_noise_variance(capture.positions[:, j], fs, shape, band))
        except CaptureError:
            pass
    return out


def measured_noise(capture: Capture) -> np.ndarray:
    """:func:`landmark_noise`, or all NaN where the capture cannot be measured (too short, not uniformly
    sampled): callers then go without the noise correction."""
    try:
        return landmark_noise(capture)
    except CaptureError:
        return np.full(len(capture.joint_names), np.nan)


def frame_noise_variance(capture: Capture, sigma: np.ndarray) -> np.ndarray:
    """Mean per-frame noise variance of the capture's samples for per-source-frame standard deviations
    ``sigma`` (resampling by interpolation averages source frames and lowers it: by (1 − u)² + u² at a frame a
    fraction u of the way between two source frames)."""
    factor = 1.0
    if capture.source_time is not None:
        _, _, u = _interpolation_weights(np.asarray(capture.source_time, float), np.asarray(capture.time, float))
        factor = float(np.mean((1.0 - u) ** 2 + u ** 2))
    return np.asarray(sigma, float) ** 2 * factor


def segment_length(capture: Capture, a: str, b: str, noise: np.ndarray | None = None) -> tuple:
    """(length, distances) between landmarks ``a`` and ``b``: the median distance over frames corrected for the
    noise bias (module docstring) with per-landmark noise ``noise`` (:func:`landmark_noise`; None: measured
    here, uncorrected where it cannot be), and the finite distances (F',)."""
    d = np.linalg.norm(capture.joint(b) - capture.joint(a), axis=1)
    d = d[np.isfinite(d)]
    if len(d) == 0:
        return float("nan"), d
    med = float(np.median(d))
    if noise is None:
        noise = measured_noise(capture)
    names = capture.joint_names
    s2 = float(np.sum(frame_noise_variance(capture, noise[[names.index(a), names.index(b)]])))
    if not np.isfinite(s2):
        return med, d
    return float(np.sqrt(max(med ** 2 - 2.0 * s2, (0.5 * med) ** 2))), d
