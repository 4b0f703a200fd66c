r"""Statistics of a fit: standard errors and identifiability, the noise floor, BIC.

**Uncertainty.** At the optimum $\hat\theta$, with the Jacobian $J$ in physical units,
$\hat\sigma^2 = SSR/(n-k)$ and $\mathrm{Cov} = \hat\sigma^2 (J^T J)^{-1}$ (an SVD of the
column-scaled Jacobian). When $J^TJ$ is near-singular the warnings say which parameters
the data cannot separate (the largest components of the smallest singular vectors, and
pairs with |correlation| > 0.99), instead of huge standard errors without comment.

**Noise floor.** The measurement noise estimated from residuals (or from a recording):
see :func:`noise_floor`.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

#: |correlation| above which two parameters are reported as not separable.
CORR_WARN = 0.99
#: Condition number of the column-scaled Jacobian above which J^T J counts as
#: near-singular (its square, ~1e10, is where Gauss-Newton loses ~10 digits).
COND_WARN = 1e5
#: Relative standard error below which a parameter counts as determined by the data.
DETERMINED_REL = 0.1


def uncertainty(J, r, values, specs, names):
    """Standard errors, correlations and identifiability warnings from J at the optimum."""
    n, k = J.shape
    warn = []
    ssr = float(np.sum(r**2))
    dof = n - k
    if dof <= 0:
        warn.append(
            f"{n} samples for {k} parameters: no degrees of freedom left for standard errors"
        )
        sigma2 = float("nan")
    else:
        sigma2 = ssr / dof
    # Scale columns by the parameter's own magnitude so singular values compare.
    D = np.array([abs(values[s.name]) if s.transform == "log" else s.scale for s in specs])
    D = np.where(D > 0, D, 1.0)
    col = np.linalg.norm(J * D[None, :], axis=0)
    dead = [names[j] for j in range(k) if not col[j] > 0]
    if dead:
        warn.append(
            f"the data carry no information about {', '.join(dead)} (the "
            f"prediction does not change with them): fix them or add recordings "
            f"that excite them"
        )
    ni = _normal_inverse(J, D)
    s, Vt = ni.s, ni.Vt
    smax = s[0] if s.size else 0.0
    cov = ni.inverse * sigma2
    cov[ni.unseen, ni.unseen] = np.inf  # directions the data do not see at all
    std = np.sqrt(np.clip(np.diag(cov), 0.0, np.inf))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(std, std)
    corr[~np.isfinite(corr)] = np.nan
    np.fill_diagonal(corr, 1.0)
    cond = float(smax / s[-1]) if s.size and s[-1] > 0 else float("inf")
    if cond > COND_WARN and k > 1:
        parts = []
        for j in range(k - 1, -1, -1):
            if not (s[j] > 0 and smax / s[j] > COND_WARN):
                break
            v = Vt[j]
            big = np.argsort(-np.abs(v))
            big = [i for i in big if abs(v[i]) > 0.3] or [int(big[0])]
            combo = " ".join(f"{v[i]:+.2f}*{names[i]}" for i in big)
            parts.append(f"{', '.join(names[i] for i in big)} (direction {combo})")
        warn.append(
            f"near-singular Gauss-Newton matrix (condition number of J^T J "
            f"{cond**2:.2g}): the data cannot separate "
            + "; ".join(parts)
            + ". Their standard errors are not meaningful: fix some of them, or add "
            "recordings that excite them differently"
        )
    pairs = [
        (names[i], names[j], corr[i, j])
        for i in range(k)
        for j in range(i + 1, k)
        if np.isfinite(corr[i, j]) and abs(corr[i, j]) > CORR_WARN
    ]
    if pairs:
        warn.append(
            "strongly correlated estimates (the data trade one for the other): "
            + ", ".join(f"{a}/{b} (corr {c:+.4f})" for a, b, c in pairs)
        )
    loose = [
        names[i]
        for i in range(k)
        if np.isfinite(std[i]) and values[names[i]] != 0 and std[i] > abs(values[names[i]])
    ]
    if loose:
        warn.append(
            f"standard error larger than the value for {', '.join(loose)}: the "
            f"data do not determine them"
        )
    return {n_: float(x) for n_, x in zip(names, std)}, corr, cov, warn


def robust_stderr(J, r, blocks, k_dof: int | None = None) -> np.ndarray:
    r"""Standard errors that hold for correlated (coloured) noise: the sandwich
    $(J^TJ)^{-1}\,(\sum_b g_b g_b^T)\,(J^TJ)^{-1}$ with $g_b = J_b^T r_b$ summed over
    `blocks` (index arrays of samples, e.g. one drive period each: the residual may be
    correlated within a block, not between blocks), scaled by $B/(B-k)$ for the `k`
    fitted parameters. White noise gives the usual standard errors in expectation; 1/f
    noise, whose slow part looks like a parameter change, gives larger ones.
    """
    J = np.asarray(J, float)
    r = np.asarray(r, float)
    k = J.shape[1]
    ni = _normal_inverse(J)
    G = np.stack([J[b].T @ r[b] for b in blocks])
    B = G.shape[0]
    kk = k if k_dof is None else k_dof
    meat = G.T @ G * (B / max(B - kk, 1))
    out = np.sqrt(np.clip(np.diag(ni.inverse @ meat @ ni.inverse), 0.0, np.inf))
    out[ni.unseen] = np.inf
    return out


def determined(values: dict, stderr: dict, specs, typical: dict | None = None) -> list[str]:
    """Names whose standard error is below :data:`DETERMINED_REL` of their magnitude
    (for a signed parameter: of the larger of its value and its typical scale)."""
    out = []
    for s in specs:
        v, e = abs(values[s.name]), stderr[s.name]
        ref = v if s.transform == "log" else max(v, (typical or {}).get(s.name, s.scale))
        if math.isfinite(e) and ref > 0 and e <= DETERMINED_REL * ref:
            out.append(s.name)
    return out


#: A probe of :func:`trace_point` moves the probed parameter by this many standard errors
#: (in its fitted variable), at most by :data:`PROBE_CAP` there.
PROBE_SIGMAS = 2.0
#: The largest probe move in the fitted variable: a factor e for a positive constant
#: (fitted in log space), one typical scale for a signed one.
PROBE_CAP = 1.0
#: A parameter whose standard error grows by more than this factor at a probe is not
#: determined: its standard error holds only at the estimate, not across the
#: uncertainty of the parameter probed.
SE_GROWTH = 2.0


def trace_point(y, cov_y, i: int, step: float) -> np.ndarray:
    r"""`y` (fitted variables) moved by `step` along parameter `i`'s linear profile
    trace: $y_i \to y_i + \Delta$ and every other parameter follows its regression on
    it, $\Delta y = \Delta\,C_{:,i}/C_{ii}$ ($C$ the covariance in the fitted
    variables). In a linear model the sum of squares rises there by
    $\Delta^2/C_{ii}$ residual variances and the Jacobian is unchanged."""
    c = np.asarray(cov_y, float)
    return np.asarray(y, float) + step * c[:, i] / c[i, i]


class _Inverse(NamedTuple):
    inverse: np.ndarray  # (J^T J)^+ in the units of J's columns
    unseen: np.ndarray  # per parameter: lies in a dropped direction
    s: np.ndarray  # singular values of J * scale
    Vt: np.ndarray  # their right singular vectors


def _normal_inverse(J, scale=None) -> _Inverse:
    """$(J^TJ)^+$ from the SVD of `J * scale` (default: columns scaled to unit norm),
    singular values below 1e-13 of the largest dropped, and per parameter whether it lies
    in a dropped direction (a direction the data do not see)."""
    J = np.asarray(J, float)
    if scale is None:
        D = np.linalg.norm(J, axis=0)
        D = 1.0 / np.where(D > 0, D, 1.0)
    else:
        D = np.asarray(scale, float)
    _, s, Vt = np.linalg.svd(J * D[None, :], full_matrices=False)
    tiny = s <= (s[0] if s.size else 0.0) * 1e-13
    s_inv = np.where(tiny, 0.0, 1.0 / np.where(tiny, 1.0, s))
    unseen = np.any(np.abs(Vt[tiny]) > 1e-3, axis=0)
    with np.errstate(over="ignore", invalid="ignore"):  # a runaway value: inf, not noise
        inverse = ((Vt.T * s_inv**2) @ Vt) * np.outer(D, D)
    return _Inverse(inverse, unseen, s, Vt)


def normal_inverse(J) -> np.ndarray:
    r"""$(J^TJ)^{+}$ from the SVD of the column-normalised `J` (columns of any scale:
    singular values below 1e-13 of the largest dropped, as in :func:`uncertainty`)."""
    return _normal_inverse(J).inverse


def se_growth(J0, J1) -> np.ndarray:
    r"""Per parameter: the white-noise standard error from Jacobian `J1` over the one
    from `J0` (both with respect to the fitted variables, $\sqrt{[(J^TJ)^{-1}]_{jj}}$):
    how much less the data pin each parameter at a probe than at the estimate."""

    def se(J):
        return np.sqrt(np.clip(np.diag(normal_inverse(J)), 0.0, np.inf))

    with np.errstate(invalid="ignore", divide="ignore"):
        return se(J1) / se(J0)


def bic(ssr: float, n: int, k: int) -> float:
    """Bayesian information criterion of a least-squares fit: n ln(SSR/n) + k ln n."""
    return n * math.log(max(ssr, 1e-300) / n) + k * math.log(n)


NOISE_BLOCK = 24  # samples per block of the noise estimators
#: E[25 % quantile of the block std of first differences] / (sqrt(2) sigma) for white
#: noise with 10 nm quantisation (measured by simulation: 0.872 +- 0.04 for 600 samples)
NOISE_Q25 = 0.8716
#: E[sqrt(25 % quantile of the time-frequency tiles / ln(4/3))] / sigma, same noise
#: (measured by simulation, 3 x 226 to 3 x 1600 samples: 0.990-0.994)
NOISE_TILE_CAL = 0.992
#: E[min of the two estimates] / sigma for that noise (0.970 at 3 x 226 samples, 0.976 at
#: 3 x 600, 0.983 at 3 x 1600): the combined estimate is divided by it
NOISE_MIN_BIAS = 0.976


def _noise_differences(residuals) -> float:
    blocks = []
    for r in residuals:
        d = np.diff(np.asarray(r, dtype=float))
        m = d.size // NOISE_BLOCK
        if m:
            blocks.append(d[: m * NOISE_BLOCK].reshape(m, NOISE_BLOCK).std(axis=1))
    if blocks and sum(b.size for b in blocks) >= 4:
        return float(np.quantile(np.concatenate(blocks), 0.25) / (np.sqrt(2) * NOISE_Q25))
    d = np.concatenate([np.diff(np.asarray(r)) for r in residuals])
    if d.size < 2:
        return float("nan")
    return float(np.std(d) / np.sqrt(2))


def _noise_tiles(residuals) -> float:
    w = np.hanning(NOISE_BLOCK + 2)[1:-1]
    tiles = []
    for r in residuals:
        r = np.asarray(r, dtype=float)
        m = r.size // NOISE_BLOCK
        if m:
            X = r[: m * NOISE_BLOCK].reshape(m, NOISE_BLOCK)
            X = X - X.mean(axis=1, keepdims=True)
            P = np.abs(np.fft.rfft(X * w, axis=1)) ** 2 / np.sum(w**2)
            tiles.append(P[:, 1:-1].ravel())  # neither the block mean nor Nyquist
    if not tiles or sum(t.size for t in tiles) < 16:
        return float("nan")
    # |X_k|^2 of white noise ~ sigma^2 Exp(1): its 25 % quantile is sigma^2 ln(4/3)
    q = float(np.quantile(np.concatenate(tiles), 0.25))
    return float(np.sqrt(q / np.log(4.0 / 3.0)) / NOISE_TILE_CAL)


def noise_floor(residuals) -> float:
    r"""The measurement noise [m] estimated from the residuals themselves.

    Two estimates, each blind to a different kind of misfit; the lower one (divided by
    :data:`NOISE_MIN_BIAS`, the bias of a minimum for pure noise) is the floor:

    - **first differences** remove what the model misses slowly, leaving $\sqrt 2\,\sigma$
      of white noise. The misfit is not slow everywhere (the rapid extension, the PE's
      ringing), so the differences are cut into blocks of :data:`NOISE_BLOCK` samples
      and the noise is read off the quietest quarter of them (the 25 % quantile of the
      block standard deviations over its value for pure noise, :data:`NOISE_Q25`);
    - **time-frequency tiles**: the power of each block's spectrum (Hann window) at each
      frequency; white noise spreads evenly over them, a misfit that is fast but
      narrow-band (a weight rattling in a play of a few nm, ~8 kHz at 25 kHz sampling:
      the differences read it as noise, 1.4x too high) fills a few of them. The 25 %
      quantile of the tiles over its value for pure noise (:data:`NOISE_TILE_CAL`).

    Both stay unbiased while up to three quarters of their blocks / tiles hold misfit.
    Pooled over the recordings (one sensor).
    """
    a = _noise_differences(residuals)
    b = _noise_tiles(residuals)
    if not np.isfinite(b):
        return a
    return float(min(a, b) / NOISE_MIN_BIAS)


#: The held-out step leaves alone every direction whose information the other recordings
#: hold less than this share of (generalised eigenvalue of $J^TJ - J_i^TJ_i$ against
#: $J^TJ$): only the left-out recording sees it, so the others cannot predict it, and
#: the linearised step along it (amplified by 1 / that share) leaves the linear regime.
LOO_SHARE_MIN = 0.1


def loo_ssr(fitres, recordings) -> float:
    r"""Held-out error: the sum over recordings of the squared residual of each one when
    the fit is done without it, by one Gauss-Newton step from the optimum,
    $\delta_{-i} = (J^TJ - J_i^TJ_i)^{+} J_i^T r_i$, held-out residual $r_i + J_i\delta_{-i}$.

    The pseudo-inverse is taken in the metric of the whole fit: with $W = (J^TJ)^{-1/2}$
    and $W (J^TJ - J_i^TJ_i) W = U \mathrm{diag}(\mu) U^T$ ($\mu_k$ the share of the
    information along direction $k$ that the other recordings hold), the directions with
    $\mu_k <$ :data:`LOO_SHARE_MIN` are left where the whole fit put them."""
    J = np.asarray(fitres.jacobian)
    nrm = np.linalg.norm(J, axis=0)
    nrm = np.where(nrm > 0, nrm, 1.0)
    Jn = J / nrm
    A = Jn.T @ Jn
    lam, V = np.linalg.eigh(A)
    keep = lam > max(lam.max(), 1e-300) * 1e-12
    W = (V[:, keep] / np.sqrt(lam[keep])) @ V[:, keep].T  # A^{-1/2} on its range
    total, i = 0.0, 0
    for rec in recordings:
        seen = rec.fit_weights() > 0  # the Jacobian has rows for the fitted samples only
        m = int(seen.sum())
        if m == 0:
            continue
        Ji, ri = Jn[i : i + m], np.asarray(fitres.residuals[rec.name])[seen]
        mu, U = np.linalg.eigh(W @ (A - Ji.T @ Ji) @ W)
        held = mu >= LOO_SHARE_MIN
        Ui = U[:, held]
        d = W @ (Ui / mu[held]) @ Ui.T @ W @ (Ji.T @ ri)
        e = ri + Ji @ d
        total += float(e @ e)
        i += m
    return total
