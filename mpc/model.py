"""Rear-axle kinematic bicycle: state [x, y, psi, v, a, delta], input [jerk, delta_rate].

With inputs held constant over a step, v, a and delta are exact polynomials in time; only x, y, psi need a
quadrature. One step uses Simpson's rule on the yaw rate and on v*cos(psi), v*sin(psi), with psi at the
midpoint from the cubic Hermite interpolant: local error O(h^5), so one step per 0.5 s interval is already
accurate to micrometres at urban speeds. The same formula, written once over an `ops` namespace, serves
numpy (the complex-step reference) and CasADi (the NLP's multiple-shooting constraint); the smoother's hot
paths, `chain` and `step_partials` (analytic Jacobians, checked against complex steps), are compiled loops of
it (`align2act.core.jit`: on 16 or 80 rows numpy's per-call cost was most of their time).
"""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from align2act.core.jit import jit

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


def step_partials(s: np.ndarray, u: np.ndarray, h: float, L: float):
    """`step` over a batch and the varying entries of its Jacobian, analytically.

    s: (N, 6), u: (N, 2) -> F (N, 6), D (N, 17) with D[:, i] the derivative JAC_VAR[i]."""
    s = np.ascontiguousarray(s, dtype=float)
    u = np.ascontiguousarray(u, dtype=float)
    F = np.empty((s.shape[0], 6))
    D = np.empty((s.shape[0], 17))
    _partials_loop(s, u, float(h), float(L), F, D)
    return F, D


@jit
def _partials_loop(s, u, h, L, F, D):
    """`step_partials` into F (N, 6) and D (N, 17), one step at a time (a compiled loop: on the 16 or 80 rows
    of a plan, numpy's per-call cost was most of the time). The derivatives follow `step` term by term:
    psi1 and psi_mid through the three yaw rates w = v tan(delta) / L, then x1, y1 through v cos(psi),
    v sin(psi) at the three Simpson nodes. Columns of the derivatives: [v, a, delta, jerk, delta_rate]."""
    k6, k8 = h / 6.0, h / 8.0
    # d v, d v_mid, d v1 and d delta_mid, d delta1 over [v, a, delta, jerk, delta_rate] (d delta = e_delta)
    gv, gvm, gv1 = (1.0, 0.0, 0.0, 0.0, 0.0), (1.0, 0.5 * h, 0.0, 0.125 * h * h, 0.0), (1.0, h, 0.0, 0.5 * h * h, 0.0)
    gd, gdm, gd1 = (0.0, 0.0, 1.0, 0.0, 0.0), (0.0, 0.0, 1.0, 0.0, 0.5 * h), (0.0, 0.0, 1.0, 0.0, h)
    for n in range(s.shape[0]):
        psi, v, a, d = s[n, 2], s[n, 3], s[n, 4], s[n, 5]
        j, r = u[n, 0], u[n, 1]
        vm = v + a * (0.5 * h) + j * (0.125 * h * h)
        v1 = v + a * h + j * (0.5 * h * h)
        t0, tm, t1 = np.tan(d), np.tan(d + r * (0.5 * h)), np.tan(d + r * h)
        w0, wm, w1 = v * t0 / L, vm * tm / L, v1 * t1 / L
        psi1 = psi + k6 * (w0 + 4.0 * wm + w1)
        psim = 0.5 * (psi + psi1) + k8 * (w0 - w1)
        c0, cm, c1 = np.cos(psi), np.cos(psim), np.cos(psi1)
        s0, sm, s1 = np.sin(psi), np.sin(psim), np.sin(psi1)
        # d w = (tan d v + v sec^2 d delta) / L at each node
        q0, qm, q1 = v * (1.0 + t0 * t0), vm * (1.0 + tm * tm), v1 * (1.0 + t1 * t1)
        dx = k6 * (v * c0 + 4.0 * vm * cm + v1 * c1)
        dy = k6 * (v * s0 + 4.0 * vm * sm + v1 * s1)
        F[n, 0] = s[n, 0] + dx
        F[n, 1] = s[n, 1] + dy
        F[n, 2] = psi1
        F[n, 3] = v1
        F[n, 4] = a + j * h
        F[n, 5] = d + r * h
        D[n, 0] = -dy  # d x1 / d psi (psi_mid and psi1 move one for one with psi)
        D[n, 6] = dx  # d y1 / d psi
        for c in range(5):
            dw0 = (t0 * gv[c] + q0 * gd[c]) / L
            dwm = (tm * gvm[c] + qm * gdm[c]) / L
            dw1 = (t1 * gv1[c] + q1 * gd1[c]) / L
            dpsi1 = k6 * (dw0 + 4.0 * dwm + dw1)
            dpsim = 0.5 * dpsi1 + k8 * (dw0 - dw1)
            D[n, 1 + c] = k6 * (gv[c] * c0 + 4.0 * gvm[c] * cm + gv1[c] * c1 - 4.0 * vm * sm * dpsim - v1 * s1 * dpsi1)
            D[n, 7 + c] = k6 * (gv[c] * s0 + 4.0 * gvm[c] * sm + gv1[c] * s1 + 4.0 * vm * cm * dpsim + v1 * c1 * dpsi1)
            D[n, 12 + c] = dpsi1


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
    """States at every step of a piecewise-constant input sequence: x0 (6,), inputs (M, 2) each held for h ->
    (M+1, 6). Same quadrature as `step` (a compiled loop, `_chain_loop`: this runs two or three times per
    smoother call, and once more per fine rollout)."""
    inputs = np.ascontiguousarray(inputs, dtype=float).reshape(-1, 2)
    x0 = np.ascontiguousarray(x0, dtype=float)
    S = np.empty((inputs.shape[0] + 1, 6))
    _chain_loop(x0, inputs, float(h), float(wheelbase), S)
    return S


@jit
def _chain_loop(x0, inputs, h, wheelbase, S):
    """`chain` into S (M+1, 6). Each component is x0 plus the running sum of its increments (the order of
    the sums of the vectorised form, x0 + cumsum(increments), which this loop replaced)."""
    for i in range(6):
        S[0, i] = x0[i]
    sx = sy = sp = sv = sa = sd = 0.0  # running sums of the increments
    w0 = x0[3] * np.tan(x0[5]) / wheelbase  # yaw rate at the start of the step
    for k in range(inputs.shape[0]):
        j, r = inputs[k, 0], inputs[k, 1]
        psi0, v0, a0, d0 = S[k, 2], S[k, 3], S[k, 4], S[k, 5]
        sa += j * h
        sd += r * h
        sv += a0 * h + j * (0.5 * h * h)
        S[k + 1, 4] = sa + x0[4]
        S[k + 1, 5] = sd + x0[5]
        v1 = sv + x0[3]
        S[k + 1, 3] = v1
        vm = v0 + a0 * (0.5 * h) + j * (0.125 * h * h)
        w1 = v1 * np.tan(S[k + 1, 5]) / wheelbase
        wm = vm * np.tan(d0 + r * (0.5 * h)) / wheelbase
        sp += (h / 6.0) * (w0 + 4.0 * wm + w1)
        psi1 = sp + x0[2]
        S[k + 1, 2] = psi1
        psim = 0.5 * (psi0 + psi1) + (h / 8.0) * (w0 - w1)
        sx += (h / 6.0) * (v0 * np.cos(psi0) + 4.0 * vm * np.cos(psim) + v1 * np.cos(psi1))
        sy += (h / 6.0) * (v0 * np.sin(psi0) + 4.0 * vm * np.sin(psim) + v1 * np.sin(psi1))
        S[k + 1, 0] = sx + x0[0]
        S[k + 1, 1] = sy + x0[1]
        w0 = w1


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
