r"""The adaptive law on a filtered parametric model: no derivative of the measurement.

The fixed-body rig obeys $m_p\ddot x_p + c_p\dot x_p + k_p x_p = k_p(d_{33}V - h)$
(eq. 6) and the Bouc-Wen law $\dot h = \theta^T u$ with
$u = [d_{33}\dot V,\ -|\dot V| h,\ -\dot V|h|]$, $\theta = (\alpha, \beta, \gamma)$.
Both sides of the Bouc-Wen law are passed through the same stable filter
$F(s) = \lambda^4/(s+\lambda)^4$ (a state-variable filter):

$$ z \equiv sF[h] = d_{33}\,sF[V] - \frac{m_p s^3 + c_p s^2 + k_p s}{k_p}F[x_p]
   \;=\; \theta^T F[u] \equiv \theta^T \phi . $$

Every operator on the left is proper ($F$ has relative degree 4, the highest power of
$s$ is 3), so $z$ comes from $x_p$ and $V$ by filtering alone: no Savitzky-Golay
derivative, no second derivative of a noisy signal next to the 7.1 kHz mode (the
mode's own dynamics $m_p s^2 + c_p s + k_p$ cancels its ringing). The default corner
$\lambda$ is the mode's angular frequency $\sqrt{k_p/m_p}$.

The regressor $\phi = F[u]$ needs $h$ inside $u$: it uses the model's own state
$\hat h$, integrated along $V$ with the current estimate (a parallel model), so no
measured quantity enters $\phi$ and the noise only enters $z$.

Discretisation (exact for the inputs as a DA converter and a sampler see them): the
command $V$ is held between samples (zero-order hold), so $h$ jumps at each sample
instant by $\Delta h_k = \theta^T u_k$ with $u_k = [d_{33}\Delta V_k, -|\Delta V_k|\bar h_k,
-\Delta V_k|\bar h_k|]$ ($\bar h_k$ the midpoint of the jump) and $F[u]$ is the filter's
response to impulses $u_k\,\delta(t - t_k)$; $V$ enters through the filter's zero-order
hold discretisation, $x_p$ through its first-order hold (linear between samples).

The law is eqs. (8)-(9) on the filtered model, with the a-priori error
$e_k = \phi_k^T\hat\theta_{k-1} - z_k$, in scaled variables
($\tilde\theta_i = \theta_i/s_i$, chosen from the data so the components of
$\tilde\phi$ are balanced) and the projection onto $|\tilde\theta| \le M_\theta$.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import scipy.linalg

ORDER = 4


def chain(lam: float) -> tuple[np.ndarray, np.ndarray]:
    """State space of four first-order lags in series: w1' = lam (u - w1), ..."""
    A = lam * (np.diag(-np.ones(ORDER)) + np.diag(np.ones(ORDER - 1), -1))
    B = np.zeros(ORDER)
    B[0] = lam
    return A, B


def discretise(lam: float, dt: float):
    """``(Phi, G0, G1)``: w(t+dt) = Phi w + G0 u0 + G1 (u1 - u0) for an input linear
    from u0 to u1 over the step (G1 = 0 part: the zero-order hold)."""
    A, B = chain(lam)
    n = ORDER
    M = np.zeros((n + 2, n + 2))
    M[:n, :n] = A * dt
    M[:n, n] = B * dt
    M[n, n + 1] = 1.0
    E = scipy.linalg.expm(M)
    return E[:n, :n], E[:n, n], E[:n, n + 1]


def derivatives(w: np.ndarray, lam: float) -> np.ndarray:
    """``[F u, s F u, s^2 F u, s^3 F u]`` from the chain's states (last axis)."""
    w1, w2, w3, w4 = (w[..., i] for i in range(ORDER))
    return np.stack(
        [
            w4,
            lam * (w3 - w4),
            lam**2 * (w2 - 2 * w3 + w4),
            lam**3 * (w1 - 3 * w2 + 3 * w3 - w4),
        ],
        axis=-1,
    )


@jax.jit
def _scan_held(Phi, G0, G1, u, du):
    def step(w, inp):
        uk, duk = inp
        return Phi @ w + G0 * uk + G1 * duk, w

    return jax.lax.scan(step, jnp.zeros(ORDER), (u, du))[1]


@jax.jit
def _scan_impulses(Phi, B, u):
    def step(W, uk):
        W = W + uk[..., None] * B
        return W @ Phi.T, W[..., -1]

    return jax.lax.scan(step, jnp.zeros(u.shape[1:] + (ORDER,)), u)[1]


def filter_samples(u: np.ndarray, lam: float, dt: float, hold: str) -> np.ndarray:
    """The chain's states at every sample time for the sampled input `u`
    (``hold="zoh"``: u held from each sample to the next; ``"foh"``: linear)."""
    Phi, G0, G1 = discretise(lam, dt)
    G1 = G1 if hold == "foh" else np.zeros_like(G1)
    du = np.diff(u, append=u[-1])
    return np.asarray(_scan_held(Phi, G0, G1, jnp.asarray(u), jnp.asarray(du)))


def filtered_target(V, x, d33, m_p, c_p, k_p, lam, dt) -> np.ndarray:
    """z = d33 s F[V] - (m_p s^3 + c_p s^2 + k_p s) F[x] / k_p at the samples [m/s]."""
    dv = derivatives(filter_samples(np.asarray(V, float), lam, dt, "zoh"), lam)
    dx = derivatives(filter_samples(np.asarray(x, float), lam, dt, "foh"), lam)
    return d33 * dv[:, 1] - (m_p * dx[:, 3] + c_p * dx[:, 2] + k_p * dx[:, 1]) / k_p


def impulse_response_samples(u: np.ndarray, lam: float, dt: float) -> np.ndarray:
    """F applied to impulses ``u[k] delta(t - t_k)`` (rows: samples, any trailing
    channels), at the sample times (the last lag's state, continuous there)."""
    Phi, _, _ = discretise(lam, dt)
    _, B = chain(lam)
    return np.asarray(_scan_impulses(Phi, B, jnp.asarray(u, dtype=float)))


@jax.jit
def filtered_law(z, dV, theta0, scale, z_scale, d33, Phi, B, gamma0, beta0, M_theta):
    r"""Run the law over the samples (one `lax.scan`). `z` [m/s] the filtered target,
    `dV` [V] the command's jump at each sample, `theta0` the scaled start, `scale` the
    parameter scales, `z_scale` [m/s]; `Phi`, `B` the chain's transition over one
    sample and its impulse input. Returns ``(theta_scaled (n, 3), e (n,), h (n,))``: e in
    units of z_scale, h the model's state [m] after each sample."""

    def step(carry, inp):
        theta, h, W = carry  # W: (3, ORDER) chain states of the regressor channels
        zk, dVk = inp
        phys = theta * scale
        # the model's jump of h at this sample (midpoint, one fixed-point pass)
        u0 = jnp.stack([d33 * dVk, -jnp.abs(dVk) * h, -dVk * jnp.abs(h)])
        h1 = h + phys @ u0
        hm = 0.5 * (h + h1)
        u = jnp.stack([d33 * dVk, -jnp.abs(dVk) * hm, -dVk * jnp.abs(hm)])
        h = h + phys @ u
        W = W + u[:, None] * B[None, :]  # impulses enter the first lag
        phi = W[:, -1] * scale / z_scale  # F u: the last lag's state
        e = phi @ theta - zk / z_scale
        mu = theta - gamma0 / (beta0 + phi @ phi) * e * phi
        nrm = jnp.sqrt(jnp.sum(mu**2))
        theta = jnp.where(nrm <= M_theta, mu, M_theta * mu / jnp.maximum(nrm, 1e-300))
        W = W @ Phi.T
        return (theta, h, W), (theta, e, h)

    init = (theta0, jnp.zeros(()), jnp.zeros((3, ORDER)))
    _, (thetas, errors, hs) = jax.lax.scan(step, init, (z, dV))
    return thetas, errors, hs
