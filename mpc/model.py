"""Rear-axle kinematic bicycle: state [x, y, psi, v, a, delta], input [jerk, delta_rate].

With inputs held constant over a step, v, a and delta are exact polynomials in time; only x, y, psi need a
quadrature. One step uses Simpson's rule on the yaw rate and on v*cos(psi), v*sin(psi), with psi at the
midpoint from the cubic Hermite interpolant: local error O(h^5), so one step per 0.5 s interval is already
accurate to micrometres at urban speeds. The same formula, written once over an `ops` namespace, serves
numpy (vectorised, with analytic Jacobians checked against complex steps) and CasADi (the NLP's
multiple-shooting constraint).
"""
from __future__ import annotations

from functools import lru_cache
from types import SimpleNamespace

import numpy as np

from .config import VehicleParameters
from .types import InitialState

NP_OPS = SimpleNamespace(cos=np.cos, sin=np.sin, tan=np.tan)
_CS_H = 1e-30  # complex-step size: exact derivatives to machine precision


def step(s, u, h, wheelbase, ops=NP_OPS):
    """One step of length h. s: 6 components [x, y, psi, v, a, delta]; u: 2 components. Returns 6 components."""
    x, y, psi, v, a, d = s
    j, r = u
    vm = v + a * (0.5 * h) + j * (0.125 * h * h)
    v1 = v + a * h + j * (0.5 * h * h)
    dm = d + r * (0.5 * h)
    d1 = d + r * h
    w0 = v * ops.tan(d) / wheelbase
    wm = vm * ops.tan(dm) / wheelbase
    w1 = v1 * ops.tan(d1) / wheelbase
    psi1 = psi + (h / 6.0) * (w0 + 4.0 * wm + w1)
    psim = 0.5 * (psi + psi1) + (h / 8.0) * (w0 - w1)
    c0, cm, c1 = ops.cos(psi), ops.cos(psim), ops.cos(psi1)
    s0, sm, s1 = ops.sin(psi), ops.sin(psim), ops.sin(psi1)
    x1 = x + (h / 6.0) * (v * c0 + 4.0 * vm * cm + v1 * c1)
    y1 = y + (h / 6.0) * (v * s0 + 4.0 * vm * sm + v1 * s1)
    a1 = a + j * h
    return x1, y1, psi1, v1, a1, d1


def discrete(s, u, dt, wheelbase, substeps=1, ops=NP_OPS):
    """Apply `step` `substeps` times over dt with constant input."""
    h = dt / substeps
    for _ in range(substeps):
        s = step(s, u, h, wheelbase, ops)
    return s


def linearize(xbar: np.ndarray, ubar: np.ndarray, dt: float, wheelbase: float, substeps: int = 1):
    """Discrete map and its exact Jacobians along a nominal (analytic derivative of `step`, chained over
    substeps).

    xbar: (N, 6), ubar: (N, 2) -> F (N, 6), A (N, 6, 6), B (N, 6, 2).
    """
    s = np.asarray(xbar, float)
    u = np.asarray(ubar, float)
    h = dt / substeps
    F, J = step_jacobian(s, u, h, wheelbase)
    A, B = J[:, :, :6], J[:, :, 6:]
    for _ in range(substeps - 1):
        F, J = step_jacobian(F, u, h, wheelbase)
        B = J[:, :, :6] @ B + J[:, :, 6:]
        A = J[:, :, :6] @ A
    return F, A, B


# Entries of the step Jacobian d step / d[x, y, psi, v, a, delta, jerk, delta_rate] that vary along the
# nominal, in the column order of `step_partials`; all other entries are the constants in JAC_CONST.
JAC_VAR = ((0, 2), (0, 3), (0, 4), (0, 5), (0, 6), (0, 7),
           (1, 2), (1, 3), (1, 4), (1, 5), (1, 6), (1, 7),
           (2, 3), (2, 4), (2, 5), (2, 6), (2, 7))


def jac_const(h: float):
    """((row, col), value) of the constant non-zero step-Jacobian entries for step length h."""
    return (((0, 0), 1.0), ((1, 1), 1.0), ((2, 2), 1.0), ((3, 3), 1.0), ((3, 4), h), ((3, 6), 0.5 * h * h),
            ((4, 4), 1.0), ((4, 6), h), ((5, 5), 1.0), ((5, 7), h))


@lru_cache(maxsize=16)
def _partial_mats(h: float, L: float):
    gv = np.array([1.0, 0.0, 0.0, 0.0, 0.0])  # d/d[v, a, delta, jerk, delta_rate]
    gvm = np.array([1.0, 0.5 * h, 0.0, 0.125 * h * h, 0.0])
    gv1 = np.array([1.0, h, 0.0, 0.5 * h * h, 0.0])
    gd, gdm, gd1 = (np.array([0.0, 0.0, 1.0, 0.0, c]) for c in (0.0, 0.5 * h, h))
    # yaw rates w = v tan(delta) / L: d w = (tan * dv + v sec^2 * d delta) / L, coefficients in `coef`
    W = np.stack([gv, gd, gvm, gdm, gv1, gd1]) / L
    M1 = (h / 6.0) * W * np.array([1, 1, 4, 4, 1, 1])[:, None]  # d psi1
    M2 = 0.5 * M1 + (h / 8.0) * W * np.array([1, 1, 0, 0, -1, -1])[:, None]  # d psi_mid
    G3 = np.stack([gv, 4.0 * gvm, gv1])
    T = np.zeros((6, 10)); T[:3, :5] = G3; T[3:, 5:] = G3
    return np.hstack([M1, M2]), T


def step_partials(s: np.ndarray, u: np.ndarray, h: float, L: float):
    """`step` over a batch and the varying entries of its Jacobian, analytically.

    s: (N, 6), u: (N, 2) -> F (N, 6), D (N, 17) with D[:, i] the derivative JAC_VAR[i]."""
    psi, v, a, d = s[:, 2], s[:, 3], s[:, 4], s[:, 5]
    j, r = u[:, 0], u[:, 1]
    vm = v + a * (0.5 * h) + j * (0.125 * h * h)
    v1 = v + a * h + j * (0.5 * h * h)
    dm = d + r * (0.5 * h)
    d1 = d + r * h
    tt = np.tan(np.stack([d, dm, d1], 1))
    vv = np.stack([v, vm, v1], 1)
    w = vv * tt / L
    psi1 = psi + (h / 6.0) * (w[:, 0] + 4.0 * w[:, 1] + w[:, 2])
    psim = 0.5 * (psi + psi1) + (h / 8.0) * (w[:, 0] - w[:, 2])
    ang = np.stack([psi, psim, psi1], 1)
    cs, sn = np.cos(ang), np.sin(ang)
    M, T = _partial_mats(float(h), float(L))
    coef = np.empty((s.shape[0], 6))
    coef[:, 0::2] = tt
    coef[:, 1::2] = vv * (1.0 + tt * tt)
    G = coef @ M  # [d psi1 | d psi_mid] over [v, a, delta, jerk, delta_rate]
    trig = np.hstack([cs, sn]) @ T
    k6 = h / 6.0
    vc = vv * cs; vs = vv * sn
    F = np.empty((s.shape[0], 6))
    dx = k6 * (vc[:, 0] + 4.0 * vc[:, 1] + vc[:, 2])
    dy = k6 * (vs[:, 0] + 4.0 * vs[:, 1] + vs[:, 2])
    F[:, 0] = s[:, 0] + dx
    F[:, 1] = s[:, 1] + dy
    F[:, 2] = psi1
    F[:, 3] = v1
    F[:, 4] = a + j * h
    F[:, 5] = d1
    D = np.empty((s.shape[0], 17))
    D[:, 0] = -dy
    D[:, 1:6] = k6 * (trig[:, :5] - (4.0 * vs[:, 1])[:, None] * G[:, 5:] - vs[:, 2:3] * G[:, :5])
    D[:, 6] = dx
    D[:, 7:12] = k6 * (trig[:, 5:] + (4.0 * vc[:, 1])[:, None] * G[:, 5:] + vc[:, 2:3] * G[:, :5])
    D[:, 12:17] = G[:, :5]
    return F, D


def step_jacobian(s: np.ndarray, u: np.ndarray, h: float, L: float):
    """`step` and its full Jacobian w.r.t. z = [x, y, psi, v, a, delta, jerk, delta_rate]: (N, 6), (N, 6, 8)."""
    F, D = step_partials(s, u, h, L)
    J = np.zeros((s.shape[0], 6, 8))
    for i, (r, c) in enumerate(JAC_VAR):
        J[:, r, c] = D[:, i]
    for (r, c), val in jac_const(h):
        J[:, r, c] = val
    return F, J


def linearize_complex_step(xbar: np.ndarray, ubar: np.ndarray, dt: float, wheelbase: float, substeps: int = 1):
    """Reference implementation of `linearize` by one batched complex-step evaluation (exact to machine
    precision, ~4x slower); kept to check the analytic Jacobians."""
    z = np.concatenate([xbar, ubar], axis=1)  # (N, 8)
    zc = z[None, :, :] + (1j * _CS_H) * np.eye(8)[:, None, :]  # (8, N, 8)
    out = discrete(tuple(zc[..., i] for i in range(6)), (zc[..., 6], zc[..., 7]), dt, wheelbase, substeps)
    out = np.stack(out, axis=-1)  # (8, N, 6)
    F = out[0].real
    J = np.transpose(out.imag, (1, 2, 0)) / _CS_H  # (N, 6, 8)
    return F, J[:, :, :6], J[:, :, 6:]


def chain(x0: np.ndarray, inputs: np.ndarray, h: float, wheelbase: float) -> np.ndarray:
    """States at every step of a piecewise-constant input sequence, vectorised over time.

    x0: (6,), inputs: (M, 2) each held for h -> (M+1, 6). Same quadrature as `step`, chained with cumsums
    (written into one output array: this runs twice per smoother call).
    """
    inputs = np.asarray(inputs, float).reshape(-1, 2)
    x0 = np.asarray(x0, float)
    m = inputs.shape[0]
    S = np.empty((m + 1, 6))
    S[0] = x0
    j, r = inputs[:, 0], inputs[:, 1]
    np.cumsum(inputs * h, axis=0, out=S[1:, 4:6])  # a, delta
    S[1:, 4:6] += x0[4:6]
    a0, d0 = S[:-1, 4], S[:-1, 5]
    np.cumsum(a0 * h + j * (0.5 * h * h), out=S[1:, 3])
    S[1:, 3] += x0[3]
    v = S[:, 3]
    v0 = v[:-1]
    vm = v0 + a0 * (0.5 * h) + j * (0.125 * h * h)
    w = v * np.tan(S[:, 5]) / wheelbase
    wm = vm * np.tan(d0 + r * (0.5 * h)) / wheelbase
    np.cumsum((h / 6.0) * (w[:-1] + 4.0 * wm + w[1:]), out=S[1:, 2])
    S[1:, 2] += x0[2]
    psi = S[:, 2]
    ang = np.concatenate([psi, 0.5 * (psi[:-1] + psi[1:]) + (h / 8.0) * (w[:-1] - w[1:])])
    c, sn = np.cos(ang), np.sin(ang)
    k = m + 1
    vc = (h / 6.0) * np.stack([v0 * c[:m] + 4.0 * vm * c[k:] + v[1:] * c[1:k],
                               v0 * sn[:m] + 4.0 * vm * sn[k:] + v[1:] * sn[1:k]], axis=1)
    np.cumsum(vc, axis=0, out=S[1:, 0:2])
    S[1:, 0:2] += x0[0:2]
    return S


def rollout(initial_state, inputs: np.ndarray, dt: float, params: VehicleParameters | None = None,
            substeps: int = 10) -> np.ndarray:
    """Fine-step integration of the bicycle under zero-order-hold inputs.

    initial_state: InitialState or (6,); inputs: (N, 2) held for dt each -> (N*substeps + 1, 6) states at
    dt/substeps spacing (substeps=10 with dt=0.1 gives the 0.01 s grid).
    """
    params = params or VehicleParameters()
    x0 = initial_state.as_array() if isinstance(initial_state, InitialState) else np.asarray(initial_state, float)
    if x0.shape != (6,):
        raise ValueError(f"rollout: initial_state must have 6 components, got shape {x0.shape}")
    if int(substeps) < 1:
        raise ValueError(f"rollout: substeps must be >= 1, got {substeps!r}")
    fine = np.repeat(np.asarray(inputs, float).reshape(-1, 2), int(substeps), axis=0)
    return chain(x0, fine, dt / int(substeps), params.wheelbase)


def yaw_rate(states: np.ndarray, wheelbase: float) -> np.ndarray:
    return states[..., 3] * np.tan(states[..., 5]) / wheelbase


def lat_accel(states: np.ndarray, wheelbase: float) -> np.ndarray:
    return states[..., 3] ** 2 * np.tan(states[..., 5]) / wheelbase


def yaw_accel(states: np.ndarray, delta_rate: np.ndarray, wheelbase: float) -> np.ndarray:
    """d/dt (v tan(delta) / L) = (a tan(delta) + v delta_rate / cos^2(delta)) / L."""
    d = states[..., 5]
    return (states[..., 4] * np.tan(d) + states[..., 3] * delta_rate / np.cos(d) ** 2) / wheelbase
