"""Noise-adaptive smoothing of joint coordinates: an empirical Wiener filter in the DCT domain, per coordinate.

The report's fixed 2 Hz Butterworth low-pass (:func:`warpgait.capture.motion.lowpass`) removes the noise above
2 Hz and keeps all of it below. How much of a joint coordinate's 0–2 Hz band is noise depends on the joint: a
knee's flexion swings ±30° and its landmarks are 40 cm apart, while an upper arm's twist about its own axis
moves by a degree and is seen only through a slightly bent elbow, so its per-frame estimate scatters by ±15°.
This filter estimates, per coordinate, how much of each frequency is movement and keeps only that
(:func:`wiener_smooth`):

1. the coordinate less its mean, in the orthonormal DCT-II;
2. its noise level from the coefficients above the movement band (6 Hz, :mod:`warpgait.capture.noise`), carried
   to every frequency with the capture's noise spectrum (``shape``: resampling colours white Kinect noise);
3. the power of each coefficient, averaged over ``smoothing_hz``;
4. gain G = max(0, 1 − α·noise / power) per coefficient: spectral subtraction with over-subtraction α = 2
   (Berouti, Schwartz & Makhoul 1979). With a power read from one recording, α = 1 lets through every
   coefficient where the noise happens to read high; α = 2 removes what is not clearly above the noise
   (power < 2 × noise) and keeps strong components nearly whole (G ≥ 0.8 at 10 × the noise); G = 0 above 6 Hz;
5. the gains applied to the coordinate continued past both ends by linear prediction (a least-squares
   autoregressive model over ``order_s``, for ``pad_s``): the DCT treats a signal as mirrored at its ends, so a
   knee angle ending mid-swing would meet its mirror image in a corner that the gains round off; continued, the
   corner lies outside the capture. A coordinate that is noise continues as its mean, adding nothing.

:func:`robust_wiener_smooth` runs it twice, the second time with the samples further than 3.5 robust SDs from
the first result replaced by it (an IK frame caught in a wrong solution must not move a mean).

Where a coordinate's movement stands far above the noise (hip and knee flexion) G ≈ 1 below 6 Hz and the filter
changes little of what the 2 Hz low-pass keeps; where there is little to see (a straight limb's twist) it returns
what the capture does show: its mean and whichever slow changes stand out of the noise. Ball joints are filtered
as rotation vectors about their mean rotation in the child frame, the tangent coordinates the IK solves for.
The root (the pelvis's position and orientation in the world) is left to the low-pass: it is no joint angle,
and shrinking its weak sway and heading wobble toward the mean biased what identification reads from it (a
twin fit's initial state and the sway a heavier trunk would damp: one vest came out −59 % with it, +10 %
without; README, Identification).

Measured on synthetic Kinect captures of the canonical walk (1.5 cm noise, 3 cm at ankles and feet, 8 seeds):
joint-angle RMS error over all components the landmarks determine 2.75° → 1.43° (IK + 2 Hz low-pass without /
with this filter); see ``tests/test_capture_roundtrip.py``.
"""

from __future__ import annotations

import numpy as np
from scipy.fft import dct, idct
from scipy.spatial.transform import Rotation

from ..model import Model
from .noise import MOVEMENT_BAND_HZ, frequencies, white_noise_variance
from .recording import CaptureError

#: fewest frames the filter works on (shorter captures are returned unchanged)
MIN_FRAMES = 48


def wiener_smooth(x: np.ndarray, fs: float, shape: np.ndarray | None = None, band: float = MOVEMENT_BAND_HZ,
                  smoothing_hz: float = 0.3, oversubtraction: float = 2.0, pad_s: float = 1.0,
                  order_s: float = 1.0) -> np.ndarray:
    """Empirical Wiener smoothing (module docstring) of a uniformly sampled signal ``x`` (F,) at ``fs`` Hz with
    noise spectrum ``shape`` (F,) (:func:`warpgait.capture.noise.noise_shape`; None: white)."""
    x = np.asarray(x, float)
    F = len(x)
    shape = np.ones(F) if shape is None else np.asarray(shape, float)
    if F < MIN_FRAMES or not np.all(np.isfinite(x)):
        return x.copy()
    try:
        s2 = white_noise_variance(x, fs, shape, band)
    except CaptureError:
        return x.copy()
    mean = float(x.mean())
    r = x - mean
    # the gain, from the capture's own spectrum
    c = dct(r, norm="ortho")
    f = frequencies(F, fs)
    half = max(int(round(0.5 * smoothing_hz / (fs / (2.0 * F)))), 1)
    power = np.convolve(np.pad(c ** 2, half, mode="reflect"), np.ones(2 * half + 1) / (2 * half + 1), mode="valid")
    gain = np.clip(1.0 - oversubtraction * s2 * shape / np.maximum(power, 1e-300), 0.0, 1.0)
    gain[f >= band] = 0.0  # above the movement band: noise by assumption
    # applied to the residual continued past both ends by linear prediction, so that the even extension the DCT
    # implies puts its kinks at the far ends of the padding rather than inside the capture
    pad = min(F // 2, int(round(pad_s * fs)))
    if pad > 0:
        order = min(int(round(order_s * fs)), F // 4)
        y = np.concatenate([_predict(r[::-1], pad, order)[::-1], r, _predict(r, pad, order)])
    else:
        y = r
    n = len(y)
    c = dct(y, norm="ortho")
    gain = np.interp(frequencies(n, fs), f, gain)
    return idct(gain * c, norm="ortho")[pad:pad + F] + mean


def _predict(x: np.ndarray, n: int, order: int) -> np.ndarray:
    """``n`` samples continuing the mean-free ``x`` by a least-squares autoregressive model of ``order`` fitted to
    it (its poles moved to radius 0.995 where the fit is unstable)."""
    if order < 1 or len(x) <= 2 * order:
        return np.full(n, x[-1])
    X = np.stack([x[k:len(x) - order + k] for k in range(order)], axis=1)
    coef, *_ = np.linalg.lstsq(X, x[order:], rcond=None)
    radius = float(np.abs(np.roots(np.concatenate([[1.0], -coef[::-1]]))).max())
    if radius >= 1.0:  # an unstable fit grows without bound: pull its poles inside the unit circle (r → 0.995)
        coef = coef * (0.995 / radius) ** (order - np.arange(order))
    buf = list(x[-order:])
    out = np.empty(n)
    for i in range(n):
        out[i] = float(np.dot(coef, buf[-order:]))
        buf.append(out[i])
    return out


def robust_wiener_smooth(x: np.ndarray, fs: float, shape: np.ndarray | None = None, k: float = 3.5,
                         **kw) -> np.ndarray:
    """:func:`wiener_smooth` that ignores outliers: samples further than ``k`` robust SDs (1.4826 × the median
    absolute deviation) from a first smoothing are replaced by it, and the signal is smoothed again (an IK frame
    that fell into the wrong solution, e.g. a straight limb twisted by 180°, must not move the mean)."""
    first = wiener_smooth(x, fs, shape, **kw)
    dev = np.abs(x - first)
    mad = 1.4826 * np.median(dev)
    bad = dev > k * max(mad, 1e-12)
    if not bad.any():
        return first
    return wiener_smooth(np.where(bad, first, x), fs, shape, **kw)


def _joint_columns(model: Model):
    """(q start, kind, qpos width) of every joint's coordinates in qpos: kind 'quat' for ball joints, 'angles' for
    hinge and universal ones; the root (free joint) is not a joint angle and is skipped."""
    qs = model.q_starts()
    for i, b in enumerate(model.bodies):
        j = b.joint
        if j.type == "free":
            continue
        if j.type == "ball":
            yield qs[i], "quat", 4
        else:
            yield qs[i], "angles", j.nv


def denoise_qpos(model: Model, qpos: np.ndarray, fs: float, shape: np.ndarray | None = None, **kw) -> np.ndarray:
    """(F, nq) MuJoCo-layout ``qpos`` with every joint coordinate passed through :func:`robust_wiener_smooth`
    (``kw``: its options); the root (position and orientation) is unchanged."""
    out = np.array(qpos, float)
    for start, kind, width in _joint_columns(model):
        sl = slice(start, start + width)
        if kind == "angles":
            x = np.unwrap(out[:, sl], axis=0)
            out[:, sl] = np.stack([robust_wiener_smooth(x[:, k], fs, shape, **kw)
                                   for k in range(width)], axis=1)
            continue
        R = Rotation.from_quat(out[:, sl][:, [1, 2, 3, 0]])
        mean = R.mean()
        v = (mean.inv() * R).as_rotvec()
        v = np.stack([robust_wiener_smooth(v[:, k], fs, shape, **kw) for k in range(3)], axis=1)
        out[:, sl] = (mean * Rotation.from_rotvec(v)).as_quat()[:, [3, 0, 1, 2]]
    return out
