"""Rear-axle kinematic bicycle: state [x, y, psi, v, a, delta], input [jerk, delta_rate].

With inputs held constant over a step, v, a and delta are exact polynomials in time; only x, y, psi need a
quadrature. One step uses Simpson's rule on the yaw rate and on v*cos(psi), v*sin(psi), with psi at the
midpoint from the cubic Hermite interpolant: local error O(h^5), so one step per 0.5 s interval is already
accurate to micrometres at urban speeds. The same formula, written once over an `ops` namespace, serves
numpy (vectorised, complex-step Jacobians) and CasADi (the NLP's multiple-shooting constraint).
"""
from __future__ import annotations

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
    """Discrete map and Jacobians along a nominal.

    xbar: (N, 6), ubar: (N, 2) -> F (N, 6), A (N, 6, 6), B (N, 6, 2), by one batched complex-step evaluation.
    """
    z = np.concatenate([xbar, ubar], axis=1)  # (N, 8)
    zc = z[None, :, :] + (1j * _CS_H) * np.eye(8)[:, None, :]  # (8, N, 8)
    out = discrete(tuple(zc[..., i] for i in range(6)), (zc[..., 6], zc[..., 7]), dt, wheelbase, substeps)
    out = np.stack(out, axis=-1)  # (8, N, 6)
    F = out[0].real
    J = np.transpose(out.imag, (1, 2, 0)) / _CS_H  # (N, 6, 8)
    return F, J[:, :, :6], J[:, :, 6:]


def chain(x0: np.ndarray, inputs: np.ndarray, h: float, wheelbase: float) -> np.ndarray:
    """States at every step of a piecewise-constant input sequence, vectorised over time.

    x0: (6,), inputs: (M, 2) each held for h -> (M+1, 6). Same quadrature as `step`, chained with cumsums.
    """
    inputs = np.asarray(inputs, float).reshape(-1, 2)
    m = inputs.shape[0]
    j, r = inputs[:, 0], inputs[:, 1]
    a = np.empty(m + 1); a[0] = x0[4]; a[1:] = x0[4] + np.cumsum(j * h)
    d = np.empty(m + 1); d[0] = x0[5]; d[1:] = x0[5] + np.cumsum(r * h)
    dv = a[:-1] * h + j * (0.5 * h * h)
    v = np.empty(m + 1); v[0] = x0[3]; v[1:] = x0[3] + np.cumsum(dv)
    v0, a0, d0 = v[:-1], a[:-1], d[:-1]
    vm = v0 + a0 * (0.5 * h) + j * (0.125 * h * h)
    dm = d0 + r * (0.5 * h)
    w = v * np.tan(d) / wheelbase
    wm = vm * np.tan(dm) / wheelbase
    dpsi = (h / 6.0) * (w[:-1] + 4.0 * wm + w[1:])
    psi = np.empty(m + 1); psi[0] = x0[2]; psi[1:] = x0[2] + np.cumsum(dpsi)
    psim = 0.5 * (psi[:-1] + psi[1:]) + (h / 8.0) * (w[:-1] - w[1:])
    dx = (h / 6.0) * (v0 * np.cos(psi[:-1]) + 4.0 * vm * np.cos(psim) + v[1:] * np.cos(psi[1:]))
    dy = (h / 6.0) * (v0 * np.sin(psi[:-1]) + 4.0 * vm * np.sin(psim) + v[1:] * np.sin(psi[1:]))
    x = np.empty(m + 1); x[0] = x0[0]; x[1:] = x0[0] + np.cumsum(dx)
    y = np.empty(m + 1); y[0] = x0[1]; y[1:] = x0[1] + np.cumsum(dy)
    return np.stack([x, y, psi, v, a, d], axis=1)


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


def wrap_angle(a):
    """Wrap to (-pi, pi]."""
    w = np.mod(np.asarray(a, float) + np.pi, 2 * np.pi) - np.pi
    return np.where(w == -np.pi, np.pi, w)
