"""Savitzky-Golay smoothing and derivatives of a uniformly sampled signal (eq. 6's route
to h in :mod:`idm_jax.adaptive`)."""

from __future__ import annotations

import numpy as np

from ._errors import AdaptiveError


def savgol_coefficients(window: int, polyorder: int, deriv: int, dt: float) -> np.ndarray:
    """Convolution weights of the Savitzky-Golay `deriv`-th derivative at the centre."""
    if window % 2 != 1 or window < polyorder + 1:
        raise AdaptiveError(
            f"Savitzky-Golay window = {window} must be odd and >= polyorder + 1 = {polyorder + 1}"
        )
    half = window // 2
    k = np.arange(-half, half + 1, dtype=float)
    A = np.vander(k, polyorder + 1, increasing=True)  # columns k^0 .. k^p
    pinv = np.linalg.pinv(A)  # (p+1, window): polynomial coefficients from samples
    return pinv[deriv] * math_factorial(deriv) / dt**deriv


def math_factorial(n: int) -> int:
    out = 1
    for i in range(2, n + 1):
        out *= i
    return out


def savgol(x, window: int, polyorder: int = 4, deriv: int = 0, dt: float = 1.0) -> np.ndarray:
    """Savitzky-Golay smoothing / derivative of uniformly sampled `x`.

    Interior points use the centred window; the first and last `window // 2` points
    use the polynomial fitted to the first / last full window, evaluated there (as
    scipy's ``mode="interp"``).
    """
    x = np.asarray(x, dtype=float)
    n = x.size
    if n < window:
        raise AdaptiveError(f"{n} samples are fewer than the Savitzky-Golay window {window}")
    c = savgol_coefficients(window, polyorder, deriv, dt)
    out = np.convolve(x, c[::-1], mode="same")
    half = window // 2
    k = np.arange(-half, half + 1, dtype=float)
    A = np.vander(k, polyorder + 1, increasing=True)
    if half:
        for seg, pos, sl in (
            (x[:window], k[:half], slice(0, half)),
            (x[-window:], k[-half:], slice(n - half, n)),
        ):
            coef = np.linalg.lstsq(A, seg, rcond=None)[0]
            out[sl] = np.polynomial.Polynomial(coef).deriv(deriv)(pos) / dt**deriv
    return out


def default_window(dt: float, span: float, polyorder: int = 4) -> int:
    """The odd window closest to `span` seconds (at least polyorder + 2, odd)."""
    w = int(round(span / dt))
    w = max(w, polyorder + 2)
    return w + 1 if w % 2 == 0 else w
