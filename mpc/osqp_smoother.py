"""LTV-QP smoother on OSQP (DESIGN §6).

Decision variables are deviations from a nominal trajectory (the re-timed reference, then the rollout of the
first solution for a second SQP pass), so the numbers OSQP sees are small and well scaled:
z = [dX_0..dX_N (6 each), dU_0..dU_{N-1} (2 each), lat/yaw-rate slacks (N+1 each), yaw-accel slacks (N),
one stop slack]. The sparsity pattern depends only on N, so the OSQP problem is set up once and every
solve only overwrites P.data, A.data, q, l, u (a numeric refactorisation, no symbolic one).
"""
from __future__ import annotations

import time

import numpy as np
import osqp
import scipy.sparse as sp

from .common import finalize, fallback, nominal_inputs
from .config import MPCConfig
from .model import chain, linearize
from .reference import GridReference, prepare
from .types import InitialState, MPCResult, Reference

INF = np.inf
# structural non-zeros of the step Jacobians dF/dx (6x6, identity included) and dF/du (6x2)
_A_MASK = np.array([
    [1, 0, 1, 1, 1, 1],
    [0, 1, 1, 1, 1, 1],
    [0, 0, 1, 1, 1, 1],
    [0, 0, 0, 1, 1, 0],
    [0, 0, 0, 0, 1, 0],
    [0, 0, 0, 0, 0, 1]], bool)
_B_MASK = np.array([[1, 1], [1, 1], [1, 1], [1, 0], [1, 0], [0, 1]], bool)


class _Pattern:
    """Accumulates COO blocks in a fixed order; maps the concatenated block values onto CSC data."""

    def __init__(self):
        self.rows, self.cols = [], []

    def add(self, r, c):
        r, c = np.broadcast_arrays(np.asarray(r).ravel(), np.asarray(c).ravel())
        self.rows.append(r); self.cols.append(c)

    def build(self, shape):
        r = np.concatenate(self.rows); c = np.concatenate(self.cols)
        m = sp.csc_matrix((np.arange(1, r.size + 1, dtype=float), (r, c)), shape=shape)
        if m.nnz != r.size:
            raise RuntimeError("duplicate entries in the QP pattern")
        self.perm = m.data.astype(np.int64) - 1
        m.data = np.ones_like(m.data)
        return m


class OsqpSmoother:
    """Persistent, warm-started OSQP LTV-QP smoother."""

    def __init__(self, config: MPCConfig | None = None):
        self.cfg = config or MPCConfig()
        self.N = self.cfg.n_steps
        self._build()
        self.reset()

    # ---------------------------------------------------------------- layout
    def _build(self):
        c, N = self.cfg, self.N
        K = N + 1
        self.nX, self.nU = 6 * K, 2 * N
        self.o_lat = self.nX + self.nU
        self.o_yr = self.o_lat + K
        self.o_ya = self.o_yr + K
        self.o_stop = self.o_ya + N
        self.nz = self.o_stop + 1
        kk, kn = np.arange(K), np.arange(N)
        ix = lambda k, i: 6 * np.asarray(k) + i
        iu = lambda k, j: self.nX + 2 * np.asarray(k) + j

        A = _Pattern(); row = 0
        # dynamics: rows 0..5 initial condition, rows 6(k+1)+i for step k
        A.add(np.arange(6), ix(0, np.arange(6)))
        A.add(6 + np.arange(6 * N), 6 + np.arange(6 * N))
        ai, aj = np.nonzero(_A_MASK)
        A.add(6 * (kn[:, None] + 1) + ai[None], ix(kn[:, None], aj[None]))
        bi, bj = np.nonzero(_B_MASK)
        A.add(6 * (kn[:, None] + 1) + bi[None], iu(kn[:, None], bj[None]))
        row = 6 * K
        self.r_box = row  # v, a, delta per knot
        A.add(row + 3 * kk[:, None] + np.arange(3)[None], ix(kk[:, None], np.array([3, 4, 5])[None])); row += 3 * K
        self.r_bern = row  # v_k + a_k dt/2 >= 0 (Bernstein: v >= 0 between knots)
        A.add(row + kn, ix(kn, 3)); A.add(row + kn, ix(kn, 4)); row += N
        self.r_inp = row
        A.add(row + np.arange(2 * N), self.nX + np.arange(2 * N)); row += 2 * N
        self.r_slk = row
        ns = self.nz - self.o_lat
        A.add(row + np.arange(ns), self.o_lat + np.arange(ns)); row += ns
        self.r_lat = row  # 2 rows per knot: g - s <= b, g + s >= -b
        for o_s, cnt, r0 in ((self.o_lat, K, None), (self.o_yr, K, None)):
            base = row
            for side in (0, 1):
                A.add(base + 2 * np.arange(cnt) + side, ix(np.arange(cnt), 3))
                A.add(base + 2 * np.arange(cnt) + side, ix(np.arange(cnt), 5))
                A.add(base + 2 * np.arange(cnt) + side, o_s + np.arange(cnt))
            row += 2 * cnt
        self.r_yr = self.r_lat + 2 * K
        self.r_ya = row
        for side in (0, 1):
            r = row + 2 * kn + side
            A.add(r, ix(kn, 3)); A.add(r, ix(kn, 4)); A.add(r, ix(kn, 5)); A.add(r, iu(kn, 1)); A.add(r, self.o_ya + kn)
        row += 2 * N
        self.r_stop = row  # n . p_k - s_stop <= n . p_stop, k = 1..N
        A.add(row + kn, ix(kn + 1, 0)); A.add(row + kn, ix(kn + 1, 1)); A.add(row + kn, np.full(N, self.o_stop))
        row += N
        self.m = row
        self.A_pat = A
        self.A = A.build((self.m, self.nz))

        P = _Pattern()
        P.add(np.arange(self.nz), np.arange(self.nz))  # full diagonal
        P.add(ix(kk, 0), ix(kk, 1))  # x-y coupling of the rotated position error
        self.P_pat = P
        self.P = P.build((self.nz, self.nz))

        self.A_const = {"ident6": np.ones(6), "identN": np.ones(6 * N),
                        "box": np.ones(3 * K), "bern_v": np.ones(N), "bern_a": np.full(N, 0.5 * c.dt),
                        "inp": np.ones(2 * N), "slk": np.ones(ns)}
        self.l = np.full(self.m, -INF); self.u = np.full(self.m, INF)
        self.solver = osqp.OSQP()
        self.solver.setup(self.P, np.zeros(self.nz), self.A, self.l, self.u, verbose=False,
                          eps_abs=c.eps_abs, eps_rel=c.eps_rel, max_iter=c.max_iter, time_limit=c.time_limit_s,
                          polishing=c.polish, warm_starting=True, adaptive_rho=True, check_termination=5,
                          scaled_termination=False)

    def reset(self) -> None:
        """Forget the warm start."""
        self._prev = None  # (z_abs, y) of the last solve

    # ---------------------------------------------------------------- assembly
    def _assemble(self, g: GridReference, xbar: np.ndarray, ubar: np.ndarray):
        c, N = self.cfg, self.N
        K = N + 1
        L = c.vehicle.wheelbase
        F, Aj, Bj = linearize(xbar[:-1], ubar, c.dt, L)
        ai, aj = np.nonzero(_A_MASK); bi, bj = np.nonzero(_B_MASK)
        v, a, d = xbar[:, 3], xbar[:, 4], xbar[:, 5]
        tn, sec2 = np.tan(d), 1.0 / np.cos(d) ** 2
        r = ubar[:, 1]
        lat_g = v * v * tn / L; lat_v = 2 * v * tn / L; lat_d = v * v * sec2 / L
        yr_g = v * tn / L; yr_v = tn / L; yr_d = v * sec2 / L
        vn, an, dn, tnn, s2n = v[:-1], a[:-1], d[:-1], tn[:-1], sec2[:-1]
        ya_g = (an * tnn + vn * r * s2n) / L
        ya_a = tnn / L; ya_v = r * s2n / L; ya_d = (an * s2n + 2 * vn * r * s2n * tnn) / L; ya_r = vn * s2n / L
        ones_k, ones_n = np.ones(K), np.ones(N)
        stop_n = g.stop_normal if g.stop_normal is not None else np.zeros(2)
        C = self.A_const
        vals = [C["ident6"], C["identN"], -Aj[:, ai, aj], -Bj[:, bi, bj], C["box"], C["bern_v"], C["bern_a"],
                C["inp"], C["slk"]]
        for gv, gd in ((lat_v, lat_d), (yr_v, yr_d)):
            vals += [gv, gd, -ones_k, gv, gd, ones_k]  # side 0: g - s <= b; side 1: g + s >= -b
        for side, sgn in ((0, -1.0), (1, 1.0)):
            vals += [ya_v, ya_a, ya_d, ya_r, sgn * ones_n]
        vals += [np.full(N, stop_n[0]), np.full(N, stop_n[1]), -ones_n]
        Ax = np.concatenate([np.ravel(v) for v in vals])[self.A_pat.perm]

        l = np.full(self.m, -INF); u = np.full(self.m, INF)
        l[:6] = u[:6] = g.x0 - xbar[0]
        defect = (F - xbar[1:]).ravel()
        l[6:6 * K] = u[6:6 * K] = defect
        # hard state bounds, knots 1..N (k = 0 is pinned by the initial condition)
        box_l = np.tile([c.v_min, c.a_min, -c.delta_max], (K, 1)) - xbar[:, 3:6]
        box_u = np.tile([INF, c.a_max, c.delta_max], (K, 1)) - xbar[:, 3:6]
        box_l[0] = -INF; box_u[0] = INF
        l[self.r_box:self.r_box + 3 * K] = box_l.ravel(); u[self.r_box:self.r_box + 3 * K] = box_u.ravel()
        bern = -(xbar[:-1, 3] + 0.5 * c.dt * xbar[:-1, 4])
        bern[0] = -INF
        l[self.r_bern:self.r_bern + N] = bern
        ul = np.tile([-c.jerk_max, -c.delta_rate_max], (N, 1)) - ubar
        uu = np.tile([c.jerk_max, c.delta_rate_max], (N, 1)) - ubar
        l[self.r_inp:self.r_inp + 2 * N] = ul.ravel(); u[self.r_inp:self.r_inp + 2 * N] = uu.ravel()
        l[self.r_slk:self.r_slk + (self.nz - self.o_lat)] = 0.0
        for r0, gval, b, cnt in ((self.r_lat, lat_g, c.lat_accel_max, K), (self.r_yr, yr_g, c.yaw_rate_max, K),
                                 (self.r_ya, ya_g, c.yaw_accel_max, N)):
            u[r0:r0 + 2 * cnt:2] = b - gval
            l[r0 + 1:r0 + 2 * cnt:2] = -b - gval
        if g.stop_normal is not None:
            bound = g.stop_point @ g.stop_normal + c.stop_margin_m * 0.0 - xbar[1:, :2] @ g.stop_normal
            u[self.r_stop:self.r_stop + N] = np.where(g.stop_active[1:], bound, INF)

        # cost: stage weights scaled by dt so N = 16 and N = 80 weigh the same horizon alike
        sc = c.dt / 0.1
        wk = np.full(K, sc); wk[0] = 0.0; wk[-1] *= c.w_terminal
        ref = g.states
        psi_r = ref[:, 2]
        ct, st = np.cos(psi_r), np.sin(psi_r)
        mxx = wk * (c.w_lon * ct * ct + c.w_lat * st * st)
        myy = wk * (c.w_lon * st * st + c.w_lat * ct * ct)
        mxy = wk * (c.w_lon - c.w_lat) * ct * st
        diagX = np.column_stack([mxx, myy, wk * c.w_heading, wk * c.w_speed, wk * c.w_accel, wk * c.w_steer])
        diagU = np.tile([sc * c.w_jerk, sc * c.w_steer_rate], (N, 1))
        nsl = self.nz - self.o_lat
        diagS = np.full(nsl, c.w_slack_l2)
        Pd = 2.0 * np.concatenate([diagX.ravel(), diagU.ravel(), diagS])
        Px = np.concatenate([Pd, 2.0 * mxy])[self.P_pat.perm]
        e = xbar - ref
        e[:, 4] = xbar[:, 4]  # acceleration is penalised absolutely (comfort), not against the reference
        q = np.zeros(self.nz)
        qX = 2.0 * diagX * e
        qX[:, 0] += 2.0 * mxy * e[:, 1]
        qX[:, 1] += 2.0 * mxy * e[:, 0]
        q[:self.nX] = qX.ravel()
        q[self.nX:self.o_lat] = 2.0 * diagU.ravel() * ubar.ravel()
        q[self.o_lat:self.o_stop] = c.w_slack_l1
        q[self.o_stop] = c.w_stop_l1
        return Px, Ax, q, l, u, F

    # ---------------------------------------------------------------- solve
    def _warm(self, xbar, ubar):
        if not (self.cfg.warm_start and self._prev is not None):
            return np.zeros(self.nz), None
        z, y = self._prev
        N = self.N
        sh = int(round(self.cfg.call_period_s / self.cfg.dt))
        X = z[:self.nX].reshape(N + 1, 6); U = z[self.nX:self.o_lat].reshape(N, 2)
        if sh > 0:
            X = np.vstack([X[sh:], np.repeat(X[-1:], sh, 0)]); U = np.vstack([U[sh:], np.repeat(U[-1:], sh, 0)])
        dz = np.zeros(self.nz)
        dz[:self.nX] = (X - xbar).ravel(); dz[self.nX:self.o_lat] = (U - ubar).ravel()
        dz[:6] = 0.0
        dz[self.o_lat:] = z[self.o_lat:]
        return dz, y

    def solve(self, reference: Reference, initial_state: InitialState) -> MPCResult:
        t0 = time.perf_counter()
        c = self.cfg
        try:
            g = prepare(reference, initial_state, c)
        except Exception as exc:  # never raise out of solve: plan a stop from a sanitised state
            from .reference import sanitize_initial, _stop_reference  # noqa: F401
            g = prepare(Reference(np.zeros(0), np.zeros((0, 3))), initial_state, c)
            g.notes.append(f"reference rejected ({type(exc).__name__}: {exc})")
        try:
            return self._solve(g, t0)
        except Exception as exc:  # numerical trouble of any kind: flagged fallback
            self.reset()
            return fallback(g, c, status="error", solve_time_s=time.perf_counter() - t0,
                            message=f"OSQP smoother error: {type(exc).__name__}: {exc}")

    def _solve(self, g: GridReference, t0: float) -> MPCResult:
        c, N = self.cfg, self.N
        xbar = g.states.copy()
        xbar[0] = g.x0
        ubar = nominal_inputs(xbar, c)
        dz0, y0 = self._warm(xbar, ubar)
        iters, passes, status = 0, 0, "unsolved"
        z_abs = None
        while passes < c.sqp_max_passes:
            Px, Ax, q, l, u, _ = self._assemble(g, xbar, ubar)
            self.solver.update(Px=Px, Ax=Ax, q=q, l=l, u=u)
            self.solver.warm_start(x=dz0, y=y0 if y0 is not None else np.zeros(self.m))
            res = self.solver.solve(raise_error=False)
            passes += 1
            iters += int(res.info.iter)
            status = str(res.info.status)
            x = res.x
            if x is None or not np.all(np.isfinite(x)) or status not in (
                    "solved", "solved inaccurate", "maximum iterations reached", "run time limit reached"):
                self.reset()
                return fallback(g, c, status=status, iterations=iters, sqp_passes=passes,
                                solve_time_s=time.perf_counter() - t0, message=f"OSQP: {status}")
            z_abs = x.copy()
            z_abs[:self.nX] += xbar.ravel(); z_abs[self.nX:self.o_lat] += ubar.ravel()
            X = z_abs[:self.nX].reshape(N + 1, 6)
            U = z_abs[self.nX:self.o_lat].reshape(N, 2)
            roll = chain(g.x0, np.clip(U, [-c.jerk_max, -c.delta_rate_max], [c.jerk_max, c.delta_rate_max]),
                         c.dt, c.vehicle.wheelbase)
            gap = float(np.max(np.hypot(*(roll[:, :2] - X[:, :2]).T)))
            y_last = res.y
            if gap <= c.sqp_gap_m:
                break
            # relinearise about the dynamically consistent rollout of this solution
            xbar, ubar = roll, U.copy()
            dz0 = np.zeros(self.nz); dz0[self.nX:] = x[self.nX:] * 0.0
            dz0[self.o_lat:] = z_abs[self.o_lat:]
            dz0[self.nX:self.o_lat] = 0.0
            y0 = y_last
        self._prev = (z_abs, y_last)
        ok = status == "solved"
        return finalize(g.x0, U, g, c, status=status, success=status in ("solved", "solved inaccurate") or ok,
                        iterations=iters, solve_time_s=time.perf_counter() - t0, sqp_passes=passes,
                        message=f"gap {gap:.3f} m")
