"""The smoother's compiled loops (align2act.core.jit) give what their own Python source gives, and what the
vectorised numpy forms they replaced gave (kept here as the oracles)."""

import numpy as np
import pytest

from align2act.core.jit import _Lazy
from mpc import InitialState, MPCConfig, Reference, common, make_smoother, model, osqp_smoother, reference
from mpc.model import chain, step_partials
from mpc.reference import _unwrap, prepare
from mpc.scenarios import benchmark_set

L = 3.089
MODULES = (model, common, reference, osqp_smoother)


def _as_python(monkeypatch):
    """Every compiled loop of the mpc package replaced by its Python source."""
    n = 0
    for mod in MODULES:
        for name, k in list(vars(mod).items()):
            if isinstance(k, _Lazy):
                monkeypatch.setattr(mod, name, k.py_func)
                n += 1
    assert n >= 15


def _random_plan(rng, n, dt):
    x0 = np.array([1.0, -2.0, rng.uniform(-3, 3), rng.uniform(0, 15), rng.uniform(-3, 2), rng.uniform(-0.3, 0.3)])
    u = rng.normal(size=(n, 2)) * [1.5, 0.05]
    return x0, u, chain(x0, u, dt, L)


def _chain_cumsum(x0, inputs, h, wheelbase):
    """The vectorised `chain` the loop replaced: every component x0 + cumsum(increments)."""
    m = inputs.shape[0]
    S = np.empty((m + 1, 6))
    S[0] = x0
    j, r = inputs[:, 0], inputs[:, 1]
    S[1:, 4:6] = np.cumsum(inputs * h, axis=0) + x0[4:6]
    a0, d0 = S[:-1, 4], S[:-1, 5]
    S[1:, 3] = np.cumsum(a0 * h + j * (0.5 * h * h)) + x0[3]
    v = S[:, 3]
    v0 = v[:-1]
    vm = v0 + a0 * (0.5 * h) + j * (0.125 * h * h)
    w = v * np.tan(S[:, 5]) / wheelbase
    wm = vm * np.tan(d0 + r * (0.5 * h)) / wheelbase
    S[1:, 2] = np.cumsum((h / 6.0) * (w[:-1] + 4.0 * wm + w[1:])) + x0[2]
    psi = S[:, 2]
    psim = 0.5 * (psi[:-1] + psi[1:]) + (h / 8.0) * (w[:-1] - w[1:])
    S[1:, 0] = np.cumsum((h / 6.0) * (v0 * np.cos(psi[:-1]) + 4.0 * vm * np.cos(psim) + v[1:] * np.cos(psi[1:])))
    S[1:, 1] = np.cumsum((h / 6.0) * (v0 * np.sin(psi[:-1]) + 4.0 * vm * np.sin(psim) + v[1:] * np.sin(psi[1:])))
    S[1:, :2] += x0[:2]
    return S


@pytest.mark.parametrize("dt", [0.1, 0.5])
def test_chain_and_step_partials(monkeypatch, dt):
    rng = np.random.default_rng(0)
    for _ in range(20):
        x0, u, S = _random_plan(rng, 16, dt)
        np.testing.assert_allclose(S, _chain_cumsum(x0, u, dt, L), rtol=0, atol=1e-12)
        # one step at a time, the model's own `step`
        s = x0
        for k in range(16):
            s = np.array(model.step(s, u[k], dt, L))
            np.testing.assert_allclose(S[k + 1], s, rtol=1e-12, atol=1e-9)
        F, D = step_partials(S[:-1], u, dt, L)
        np.testing.assert_allclose(F, S[1:], rtol=0, atol=1e-9)
        with monkeypatch.context() as m:
            _as_python(m)
            np.testing.assert_allclose(chain(x0, u, dt, L), S, rtol=0, atol=1e-12)
            F1, D1 = step_partials(S[:-1], u, dt, L)
        np.testing.assert_allclose(F1, F, rtol=0, atol=1e-12)
        np.testing.assert_allclose(D1, D, rtol=0, atol=1e-12)


def test_unwrap_is_numpys():
    rng = np.random.default_rng(1)
    for n in (0, 1, 2, 50):
        a = rng.uniform(-20, 20, n)
        np.testing.assert_allclose(_unwrap(a), np.unwrap(a), rtol=0, atol=1e-12)
        np.testing.assert_allclose(_unwrap.py_func(a), np.unwrap(a), rtol=0, atol=1e-12)


def _retime_numpy(spd, kap, sf, v0, s_stop, cfg):
    """The vectorised re-timing passes the loop replaced (np.minimum.accumulate on v^2(s))."""
    ak = np.maximum(np.abs(kap), 1e-9)
    vlim = np.minimum.reduce([spd, np.sqrt(cfg.retime_lat_accel / ak), cfg.retime_yaw_rate / ak])
    if s_stop is not None:
        vlim = np.where(sf >= s_stop, 0.0, vlim)
    bwd = np.minimum.accumulate((vlim ** 2 + 2 * cfg.retime_decel * sf)[::-1])[::-1] - 2 * cfg.retime_decel * sf
    bwd[0] = v0 ** 2
    fwd = np.minimum.accumulate(bwd - 2 * cfg.retime_accel * sf) + 2 * cfg.retime_accel * sf
    vnew = np.sqrt(np.maximum(np.maximum(fwd, v0 ** 2 + 2 * cfg.a_min * sf), 0.0))
    return vnew, bool(np.any(spd[1:] - vnew[1:] > 1e-3 * (1.0 + spd[1:])))


@pytest.mark.parametrize("s_stop", [None, 12.0])
def test_retime_profile_is_the_vectorised_passes(s_stop):
    cfg = MPCConfig()
    rng = np.random.default_rng(2)
    for _ in range(20):
        spd = np.abs(rng.normal(8.0, 3.0, 161))
        kap = rng.normal(0.0, 0.05, 161) * (rng.uniform(size=161) < 0.5)
        sf = np.concatenate([[0.0], np.cumsum(0.5 * (spd[1:] + spd[:-1]) * 0.05)])
        v0 = rng.uniform(0.0, 15.0)
        want, want_retimed = _retime_numpy(spd, kap, sf, v0, s_stop, cfg)
        for fn in (reference._retime_profile, reference._retime_profile.py_func):
            got = np.empty(161)
            retimed = fn(spd, kap, sf, v0, s_stop is not None, s_stop or 0.0, cfg.retime_lat_accel,
                         cfg.retime_yaw_rate, cfg.retime_decel, cfg.retime_accel, cfg.a_min, got)
            np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
            assert retimed == want_retimed


@pytest.mark.parametrize("dt", [0.1, 0.5])
def test_prepare_compiled_equals_python(monkeypatch, dt):
    """Every benchmark family (cruise, turns that get re-timed, stops, garbage) and a shuffled reference."""
    cfg = MPCConfig(dt=dt)
    cases = [(r, i) for _, r, i in benchmark_set()]
    t = np.arange(1, 81) * 0.1
    cases.append((Reference(t[::-1], np.column_stack([10 * t, 0 * t, 0 * t])[::-1]), InitialState(0, 0, 0, 10.0)))
    got = [prepare(r, i, cfg) for r, i in cases]
    _as_python(monkeypatch)
    for (r, i), g in zip(cases, got):
        want = prepare(r, i, cfg)
        np.testing.assert_allclose(g.states, want.states, rtol=0, atol=1e-12)
        assert g.notes == want.notes and g.retimed == want.retimed
    assert any(g.retimed for g in got) and any(g.stop_normal is not None for g in got)


def _violations_numpy(states, inputs, cfg):
    """The vectorised extremes `_extremes` replaced (before HARD_TOL and the bounds)."""
    v, a, d = states[:, 3], states[:, 4], states[:, 5]
    j = inputs[:, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        ts = np.where(j > 1e-12, -a[:-1] / j, -1.0)
    vm = np.where((ts > 0) & (ts < cfg.dt), v[:-1] + a[:-1] * ts + 0.5 * j * ts * ts, np.inf)
    return (a.min(), a.max(), np.abs(j).max(), np.abs(d).max(), np.abs(inputs[:, 1]).max(), min(v.min(), vm.min()),
            np.abs(model.lat_accel(states, L)).max(), np.abs(model.yaw_rate(states, L)).max(),
            np.abs(model.yaw_accel(states[:-1], inputs[:, 1], L)).max())


def test_finalize_and_projection_compiled_equal_python(monkeypatch):
    cfg = MPCConfig(dt=0.5)
    g = make_smoother(cfg)._cruise_grid(10.0)
    rng = np.random.default_rng(4)
    plans = [_random_plan(rng, 16, cfg.dt) for _ in range(30)]
    for _, u, S in plans:
        ext = common._extremes(S, u, cfg.dt, L)
        np.testing.assert_allclose(ext, _violations_numpy(S, u, cfg), rtol=1e-12, atol=1e-12)
    kw = dict(status="", success=True, iterations=0, solve_time_s=0.0, sqp_passes=0)
    got = [common.finalize(x0, u, g, cfg, **kw) for x0, u, _ in plans]
    box = [-cfg.jerk_max, -cfg.delta_rate_max], [cfg.jerk_max, cfg.delta_rate_max]
    assert sum(np.abs(r.inputs - np.clip(u, *box)).max() > 1e-6 for r, (_, u, _) in zip(got, plans)) > 5  # projected
    _as_python(monkeypatch)
    for r, (x0, u, _) in zip(got, plans):
        want = common.finalize(x0, u, g, cfg, **kw)
        np.testing.assert_allclose(r.inputs, want.inputs, rtol=0, atol=1e-12)
        np.testing.assert_allclose(r.states, want.states, rtol=0, atol=1e-9)
        assert r.violations.keys() == want.violations.keys()
        np.testing.assert_allclose(list(r.violations.values()), list(want.violations.values()), rtol=0, atol=1e-12)


def _assemble_numpy(sm, g, xbar, ubar):
    """The vectorised QP assembly the loops replaced (Ax's varying entries in the order of its blocks)."""
    c, N = sm.cfg, sm.N
    K = N + 1
    F, D = step_partials(xbar[:-1], ubar, c.dt, L)
    v, a, d = xbar[:, 3], xbar[:, 4], xbar[:, 5]
    tn = np.tan(d); sec2 = 1.0 + tn * tn
    r = ubar[:, 1]
    vn, an, tnn, s2n = v[:-1], a[:-1], tn[:-1], sec2[:-1]
    lat_v = 2 * v * tn / L; lat_d = v * v * sec2 / L
    yr_v = tn / L; yr_d = v * sec2 / L
    ya = (r * s2n / L, tnn / L, (an * s2n + 2 * vn * r * s2n * tnn) / L, vn * s2n / L)
    stop_n = g.stop_normal if g.stop_normal is not None else np.zeros(2)
    Ax = sm.Ax0.copy()
    dest = np.concatenate([sm._A_dyn.ravel(), sm._A_lat.ravel(), sm._A_yr.ravel(), sm._A_ya.ravel(),
                           sm._A_stop.ravel()])
    Ax[dest] = np.concatenate([-D.T.ravel(), lat_v, lat_d, lat_v, lat_d, yr_v, yr_d, yr_v, yr_d, *ya, *ya,
                               np.full(N, stop_n[0]), np.full(N, stop_n[1])])
    l = sm.l0.copy(); u = sm.u0.copy()
    l[:6] = u[:6] = g.x0 - xbar[0]
    l[6:6 * K] = u[6:6 * K] = (F - xbar[1:]).ravel()
    l[sm.r_box:sm.r_bern] -= xbar[:, 3:6].ravel()
    u[sm.r_box:sm.r_bern] -= xbar[:, 3:6].ravel()
    bern = -(xbar[:-1, 3] + 0.5 * c.dt * xbar[:-1, 4])
    bern[0] = -osqp_smoother.INF
    l[sm.r_bern:sm.r_bern + N] = bern
    l[sm.r_inp:sm.r_slk] -= ubar.ravel()
    u[sm.r_inp:sm.r_slk] -= ubar.ravel()
    lat_g = v * v * tn / L; yr_g = v * tn / L; ya_g = (an * tnn + vn * r * s2n) / L
    for r0, gval, b, cnt in ((sm.r_lat, lat_g, c.lat_accel_max, K), (sm.r_yr, yr_g, c.yaw_rate_max, K),
                             (sm.r_ya, ya_g, c.yaw_accel_max, N)):
        u[r0:r0 + 2 * cnt:2] = b - gval
        l[r0 + 1:r0 + 2 * cnt:2] = -b - gval
    if g.stop_normal is not None:
        bound = g.stop_point @ g.stop_normal - xbar[1:, :2] @ g.stop_normal
        u[sm.r_stop:sm.r_stop + N] = np.where(g.stop_active[1:], bound, osqp_smoother.INF)
    ref = g.states
    ct, st = np.cos(ref[:, 2]), np.sin(ref[:, 2])
    mxx = sm.wk * (c.w_lon * ct * ct + c.w_lat * st * st)
    myy = sm.wk * (c.w_lon * st * st + c.w_lat * ct * ct)
    mxy = sm.wk * (c.w_lon - c.w_lat) * ct * st
    Px = sm.Px0.copy()
    Px[sm._P_pos.ravel()] = 2.0 * np.concatenate([mxx, myy, mxy])
    e = xbar - ref
    e[:, 4] = xbar[:, 4]
    q = sm.q0.copy()
    qX = 2.0 * sm.diagX * e
    qX[:, 0] = 2.0 * (mxx * e[:, 0] + mxy * e[:, 1])
    qX[:, 1] = 2.0 * (myy * e[:, 1] + mxy * e[:, 0])
    q[:sm.nX] = qX.ravel()
    q[sm.nX:sm.o_lat] = 2.0 * (sm.diagU * ubar).ravel()
    return Px, Ax, q, l, u


@pytest.mark.parametrize("dt", [0.1, 0.5])
def test_qp_assembly_compiled_python_and_vectorised_agree(monkeypatch, dt):
    cfg = MPCConfig(dt=dt)
    sm = make_smoother(cfg)
    rng = np.random.default_rng(5)
    cases = []
    for _, r, i in benchmark_set():
        g = prepare(r, i, cfg)
        _, u, S = _random_plan(rng, sm.N, dt)
        cases.append((g, S + rng.normal(scale=0.1, size=S.shape), u))
    assert any(g.stop_normal is not None for g, _, _ in cases)
    got = [sm._assemble(*c) for c in cases]
    for c, qp in zip(cases, got):
        for a, b in zip(qp, _assemble_numpy(sm, *c)):
            np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12)
    _as_python(monkeypatch)
    for c, qp in zip(cases, got):
        for a, b in zip(qp, sm._assemble(*c)):
            np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12)


def test_warm_start_shift_compiled_equals_python(monkeypatch):
    sm = make_smoother(MPCConfig(dt=0.5))
    rng = np.random.default_rng(6)
    src = rng.normal(size=sm.m)
    got = np.zeros(sm.m)
    osqp_smoother._shift_into(src, *sm._yshift, got)
    dest, i0, i1, w = sm._yshift
    want = np.zeros(sm.m)
    want[dest] = (1.0 - w) * src[i0] + w * src[i1]
    np.testing.assert_array_equal(got, want)
    again = np.zeros(sm.m)
    osqp_smoother._shift_into.py_func(src, *sm._yshift, again)
    np.testing.assert_array_equal(again, want)


def test_smoother_makes_every_loop_ready_before_its_first_solve():
    """Construction compiles (or loads) every loop, those a first cold solve does not reach included, so
    that a planner's warm-up step covers them all."""
    make_smoother(MPCConfig(dt=0.5))
    lazy = [k for mod in MODULES for k in vars(mod).values() if isinstance(k, _Lazy)]
    assert len(lazy) >= 15 and all(k._compiled is not None for k in lazy)
