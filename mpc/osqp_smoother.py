"""LTV-QP smoother on OSQP (DESIGN §6).

Decision variables are deviations from a nominal trajectory, so the numbers OSQP sees are small and well
scaled: z = [dX_0..dX_N (6 each), dU_0..dU_{N-1} (2 each), lat/yaw-rate slacks (N+1 each), yaw-accel slacks
(N), one stop slack]. The nominal is the re-timed reference on a cold start and the previous solution shifted
by the call period and rolled out from the new state on a warm start (dynamically consistent, so the first
linearisation is usually good enough: no second SQP pass); the rollout of a solution is the nominal of a
second pass, run only when the linearisation gap exceeds `sqp_gap_m`.

The sparsity pattern depends only on N: the OSQP problem is set up once, and each solve writes the
time-varying entries into preallocated CSC data vectors through index maps computed at build time (one
vectorised scatter for A, one for P), then calls `update` (a numeric refactorisation, no symbolic one).
Primal and dual warm starts are both shifted in time with precomputed interpolation maps.
"""
from __future__ import annotations

import time

import numpy as np
import osqp
import scipy.sparse as sp

from .common import fallback, finalize, guarded_solve, nominal_inputs
from .config import MPCConfig
from .model import JAC_VAR, chain, jac_const, step_partials
from .reference import GridReference
from .types import InitialState, MPCResult, Reference

INF = 1e30  # OSQP_INFTY: passing it directly spares the wrapper's clipping
_V_NOMINAL_MIN = 0.5  # m/s: below this the shifted warm nominal is replaced by the reference (see _nominal)
_OK_STATUS = ("solved", "solved inaccurate", "maximum iterations reached", "run time limit reached")


class _Pattern:
    """Accumulates COO blocks in a fixed order; `build` gives the CSC matrix and, per block, the positions of
    its entries in the CSC data vector (so a block's values are written with one scatter)."""

    def __init__(self):
        self.rows, self.cols, self.sizes = [], [], []

    def add(self, r, c) -> int:
        r, c = np.broadcast_arrays(np.asarray(r).ravel(), np.asarray(c).ravel())
        self.rows.append(r); self.cols.append(c); self.sizes.append(r.size)
        return len(self.sizes) - 1

    def build(self, shape):
        r = np.concatenate(self.rows); c = np.concatenate(self.cols)
        m = sp.csc_matrix((np.arange(1, r.size + 1, dtype=float), (r, c)), shape=shape)
        if m.nnz != r.size:
            raise RuntimeError("duplicate entries in the QP pattern")
        perm = m.data.astype(np.int64) - 1  # CSC position -> concatenated index
        inv = np.empty_like(perm); inv[perm] = np.arange(perm.size)
        ends = np.cumsum(self.sizes)
        self.dest = [inv[e - n:e] for n, e in zip(self.sizes, ends)]
        m.data = np.zeros_like(m.data)
        return m


def _shift_map(count: int, stride: int, base: int, frac: float, first: int = 0):
    """Source rows and weights to evaluate a per-knot block `frac` knots later (linear interpolation, held at
    the end). Returns (dest, i0, i1, w) index arrays over the block's `count * stride` entries."""
    k = np.arange(count)
    pos = np.minimum(k + frac, count - 1)
    k0 = np.floor(pos).astype(np.int64); k1 = np.minimum(k0 + 1, count - 1); w = pos - k0
    c = np.arange(stride)
    dest = base + stride * (first + k)[:, None] + c
    return (dest.ravel(), (base + stride * (first + k0)[:, None] + c).ravel(),
            (base + stride * (first + k1)[:, None] + c).ravel(), np.repeat(w, stride))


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

        A = _Pattern()
        const, var = [], []  # (block, values) written once / block ids written every solve, in order
        # dynamics: rows 0..5 initial condition, rows 6(k+1)+i for step k
        const.append((A.add(np.arange(6), ix(0, np.arange(6))), 1.0))
        const.append((A.add(6 + np.arange(6 * N), 6 + np.arange(6 * N)), 1.0))
        # step Jacobian: varying entries (model.JAC_VAR, one scatter per solve) and constants (once)
        col = lambda k, jc: ix(k, jc) if jc < 6 else iu(k, jc - 6)
        for rr, cc in JAC_VAR:
            var.append(A.add(6 * (kn + 1) + rr, col(kn, cc)))
        for (rr, cc), val in jac_const(c.dt):
            const.append((A.add(6 * (kn + 1) + rr, col(kn, cc)), -val))
        row = 6 * K
        self.r_box = row  # v, a, delta per knot
        const.append((A.add(row + 3 * kk[:, None] + np.arange(3)[None], ix(kk[:, None], np.array([3, 4, 5])[None])),
                      1.0)); row += 3 * K
        self.r_bern = row  # v_k + a_k dt/2 >= 0 (Bernstein: v >= 0 between knots)
        const.append((A.add(row + kn, ix(kn, 3)), 1.0)); const.append((A.add(row + kn, ix(kn, 4)), 0.5 * c.dt))
        row += N
        self.r_inp = row
        const.append((A.add(row + np.arange(2 * N), self.nX + np.arange(2 * N)), 1.0)); row += 2 * N
        self.r_slk = row
        ns = self.nz - self.o_lat
        const.append((A.add(row + np.arange(ns), self.o_lat + np.arange(ns)), 1.0)); row += ns
        self.r_lat = row  # 2 rows per knot: g - s <= b, g + s >= -b
        for o_s, cnt in ((self.o_lat, K), (self.o_yr, K)):
            for side in (0, 1):
                rr = row + 2 * np.arange(cnt) + side
                var.append(A.add(rr, ix(np.arange(cnt), 3)))
                var.append(A.add(rr, ix(np.arange(cnt), 5)))
                const.append((A.add(rr, o_s + np.arange(cnt)), -1.0 if side == 0 else 1.0))
            row += 2 * cnt
        self.r_yr = self.r_lat + 2 * K
        self.r_ya = row
        for side in (0, 1):
            rr = row + 2 * kn + side
            for col in (ix(kn, 3), ix(kn, 4), ix(kn, 5), iu(kn, 1)):
                var.append(A.add(rr, col))
            const.append((A.add(rr, self.o_ya + kn), -1.0 if side == 0 else 1.0))
        row += 2 * N
        self.r_stop = row  # n . p_k - s_stop <= n . p_stop, k = 1..N
        var.append(A.add(row + kn, ix(kn + 1, 0))); var.append(A.add(row + kn, ix(kn + 1, 1)))
        const.append((A.add(row + kn, np.full(N, self.o_stop)), -1.0))
        row += N
        self.m = row
        self.A = A.build((self.m, self.nz))
        self.Ax0 = np.zeros(self.A.nnz)
        for b, val in const:
            self.Ax0[A.dest[b]] = val
        self._A_var = np.concatenate([A.dest[b] for b in var])

        # cost: stage weights scaled by dt so N = 16 and N = 80 weigh the same horizon alike
        P = _Pattern()
        pd = P.add(np.arange(self.nz), np.arange(self.nz))  # full diagonal
        pc = P.add(ix(kk, 0), ix(kk, 1))  # x-y coupling of the rotated position error
        self.P = P.build((self.nz, self.nz))
        sc = c.dt / 0.1
        self.wk = np.full(K, sc); self.wk[0] = 0.0; self.wk[-1] *= c.w_terminal
        self.diagX = np.column_stack([np.zeros((K, 2)), self.wk[:, None] * [c.w_heading, c.w_speed, c.w_accel,
                                                                            c.w_steer]])
        self.diagU = np.tile([sc * c.w_jerk, sc * c.w_steer_rate], (N, 1))
        Pd = 2.0 * np.concatenate([self.diagX.ravel(), self.diagU.ravel(), np.full(ns, c.w_slack_l2)])
        self.Px0 = np.zeros(self.P.nnz)
        self.Px0[P.dest[pd]] = Pd
        self._P_var = np.concatenate([P.dest[pd][ix(kk, 0)], P.dest[pd][ix(kk, 1)], P.dest[pc]])
        self.q0 = np.zeros(self.nz)
        self.q0[self.o_lat:self.o_stop] = c.w_slack_l1
        self.q0[self.o_stop] = c.w_stop_l1

        # bound templates: the per-solve parts are overwritten
        self.l0 = np.full(self.m, -INF); self.u0 = np.full(self.m, INF)
        self.box_l = np.tile([c.v_min, c.a_min, -c.delta_max], (K, 1)); self.box_l[0] = -INF
        self.box_u = np.tile([INF, c.a_max, c.delta_max], (K, 1)); self.box_u[0] = INF
        self.inp_l = np.tile([-c.jerk_max, -c.delta_rate_max], (N, 1))
        self.inp_u = -self.inp_l
        self.l0[self.r_slk:self.r_slk + ns] = 0.0

        # time-shift maps for the warm start (fraction of a knot per call period)
        frac = c.call_period_s / c.dt
        zb = [_shift_map(K, 1, self.o_lat, frac), _shift_map(K, 1, self.o_yr, frac),
              _shift_map(N, 1, self.o_ya, frac)]
        yb = [_shift_map(K, 6, 0, frac), _shift_map(K, 3, self.r_box, frac), _shift_map(N, 1, self.r_bern, frac),
              _shift_map(N, 2, self.r_inp, frac), _shift_map(K, 1, self.r_slk, frac),
              _shift_map(K, 1, self.r_slk + K, frac), _shift_map(N, 1, self.r_slk + 2 * K, frac),
              _shift_map(K, 2, self.r_lat, frac), _shift_map(K, 2, self.r_yr, frac),
              _shift_map(N, 2, self.r_ya, frac), _shift_map(N, 1, self.r_stop, frac)]
        cat = lambda bl: tuple(np.concatenate([b[i] for b in bl]) for i in range(4))
        self._zshift, self._yshift = cat(zb), cat(yb)
        uk = _shift_map(N, 2, 0, frac)
        self._ushift = (uk[1], uk[2], uk[3])
        self._r_stop_slack = self.r_slk + 2 * K + N  # the stop slack's bound row: not time-indexed, kept

        # set up on real numbers (a straight cruise), so the equality rows, the scaling and rho start from
        # realistic values rather than from the bare pattern
        g = self._cruise_grid(10.0)
        Px, Ax, q, l, u = self._assemble(g, g.states, nominal_inputs(g.states, c))
        self.solver = osqp.OSQP()
        self.solver.setup(sp.csc_matrix((Px, self.P.indices, self.P.indptr), shape=self.P.shape), q,
                          sp.csc_matrix((Ax, self.A.indices, self.A.indptr), shape=self.A.shape), l, u,
                          verbose=False, eps_abs=c.eps_abs, eps_rel=c.eps_rel, max_iter=c.max_iter,
                          time_limit=c.time_limit_s, polishing=c.polish, warm_starting=True, adaptive_rho=True,
                          adaptive_rho_interval=c.osqp_rho_interval, check_termination=c.osqp_check_every,
                          scaling=c.osqp_scaling, rho=c.osqp_rho, scaled_termination=False)

    def _cruise_grid(self, v: float) -> GridReference:
        t = np.arange(self.N + 1) * self.cfg.dt
        st = np.zeros((self.N + 1, 6)); st[:, 0] = v * t; st[:, 3] = v
        return GridReference(times=t, states=st, x0=st[0].copy())

    def reset(self) -> None:
        """Forget the warm start (OSQP keeps the step size rho it adapted; resetting it measured no better)."""
        self._prev = None  # (U_abs (N, 2), z (nz,), y (m,)) of the last solve

    # ---------------------------------------------------------------- assembly
    def _assemble(self, g: GridReference, xbar: np.ndarray, ubar: np.ndarray):
        """QP data (Px, Ax, q, l, u) for deviations from the nominal (xbar (N+1, 6), ubar (N, 2))."""
        c, N = self.cfg, self.N
        K = N + 1
        L = c.vehicle.wheelbase
        F, D = step_partials(xbar[:-1], ubar, c.dt, L)
        v, a, d = xbar[:, 3], xbar[:, 4], xbar[:, 5]
        tn = np.tan(d); sec2 = 1.0 + tn * tn
        r = ubar[:, 1]
        vn, an, tnn, s2n = v[:-1], a[:-1], tn[:-1], sec2[:-1]
        lat_v = 2 * v * tn / L; lat_d = v * v * sec2 / L
        yr_v = tn / L; yr_d = v * sec2 / L
        ya_a = tnn / L; ya_v = r * s2n / L; ya_d = (an * s2n + 2 * vn * r * s2n * tnn) / L; ya_r = vn * s2n / L
        stop_n = g.stop_normal if g.stop_normal is not None else np.zeros(2)
        ya = (ya_v, ya_a, ya_d, ya_r)
        Ax = self.Ax0.copy()
        Ax[self._A_var] = np.concatenate([-D.T.ravel(),
                                          lat_v, lat_d, lat_v, lat_d, yr_v, yr_d, yr_v, yr_d, *ya, *ya,
                                          np.full(N, stop_n[0]), np.full(N, stop_n[1])])

        l = self.l0.copy(); u = self.u0.copy()
        l[:6] = u[:6] = g.x0 - xbar[0]
        l[6:6 * K] = u[6:6 * K] = (F - xbar[1:]).ravel()
        l[self.r_box:self.r_box + 3 * K] = (self.box_l - xbar[:, 3:6]).ravel()
        u[self.r_box:self.r_box + 3 * K] = (self.box_u - xbar[:, 3:6]).ravel()
        bern = -(xbar[:-1, 3] + 0.5 * c.dt * xbar[:-1, 4])
        bern[0] = -INF
        l[self.r_bern:self.r_bern + N] = bern
        l[self.r_inp:self.r_inp + 2 * N] = (self.inp_l - ubar).ravel()
        u[self.r_inp:self.r_inp + 2 * N] = (self.inp_u - ubar).ravel()
        lat_g = v * v * tn / L; yr_g = v * tn / L; ya_g = (an * tnn + vn * r * s2n) / L
        for r0, gval, b, cnt in ((self.r_lat, lat_g, c.lat_accel_max, K), (self.r_yr, yr_g, c.yaw_rate_max, K),
                                 (self.r_ya, ya_g, c.yaw_accel_max, N)):
            u[r0:r0 + 2 * cnt:2] = b - gval
            l[r0 + 1:r0 + 2 * cnt:2] = -b - gval
        if g.stop_normal is not None:
            bound = g.stop_point @ g.stop_normal - xbar[1:, :2] @ g.stop_normal
            u[self.r_stop:self.r_stop + N] = np.where(g.stop_active[1:], bound, INF)

        ref = g.states
        ct, st = np.cos(ref[:, 2]), np.sin(ref[:, 2])
        wk = self.wk
        mxx = wk * (c.w_lon * ct * ct + c.w_lat * st * st)
        myy = wk * (c.w_lon * st * st + c.w_lat * ct * ct)
        mxy = wk * (c.w_lon - c.w_lat) * ct * st
        Px = self.Px0.copy()
        Px[self._P_var] = 2.0 * np.concatenate([mxx, myy, mxy])
        e = xbar - ref
        e[:, 4] = xbar[:, 4]  # acceleration is penalised absolutely (comfort), not against the reference
        q = self.q0.copy()
        qX = 2.0 * self.diagX * e
        qX[:, 0] = 2.0 * (mxx * e[:, 0] + mxy * e[:, 1])
        qX[:, 1] = 2.0 * (myy * e[:, 1] + mxy * e[:, 0])
        q[:self.nX] = qX.ravel()
        q[self.nX:self.o_lat] = 2.0 * (self.diagU * ubar).ravel()
        return Px, Ax, q, l, u

    def _load(self, g, xbar, ubar):
        Px, Ax, q, l, u = self._assemble(g, xbar, ubar)
        self.solver.update(Px=Px, Ax=Ax, q=q, l=l, u=u)

    # ---------------------------------------------------------------- warm start
    def _nominal(self, g: GridReference):
        """Nominal (xbar, ubar) and warm start (dz, y). Cold: the reference (its own implied inputs), no
        warm start. Warm: the previous inputs shifted by the call period and rolled out from the new initial
        state; slacks and duals shifted alike."""
        c = self.cfg
        if not (c.warm_start and self._prev is not None):
            return self._cold_nominal(g) + (None, None)
        U, z, y = self._prev
        i0, i1, w = self._ushift
        Uf = U.ravel()
        ubar = ((1.0 - w) * Uf[i0] + w * Uf[i1]).reshape(-1, 2)
        np.clip(ubar, [-c.jerk_max, -c.delta_rate_max], [c.jerk_max, c.delta_rate_max], out=ubar)
        xbar = chain(g.x0, ubar, c.dt, c.vehicle.wheelbase)
        dest, i0, i1, w = self._zshift
        dz = np.zeros(self.nz)
        dz[dest] = (1.0 - w) * z[i0] + w * z[i1]
        dz[self.o_stop] = z[self.o_stop]
        dest, i0, i1, w = self._yshift
        y0 = np.zeros(self.m)
        y0[dest] = (1.0 - w) * y[i0] + w * y[i1]
        y0[self._r_stop_slack] = y[self._r_stop_slack]
        if not np.all(np.isfinite(xbar)):
            return self._cold_nominal(g) + (None, None)
        if xbar[:, 3].min() < _V_NOMINAL_MIN:
            # a plan that stops: linearising about a stopped, shifted plan leaves ADMM with many degenerate
            # active bounds (v, v + a dt/2, a) at slightly wrong knots (measured: up to ~1900 iterations);
            # about the reference it converges in tens. Keep the shifted slacks and duals.
            xbar, ubar = self._cold_nominal(g)
            dz[:self.o_lat] = 0.0
        return xbar, ubar, dz, y0

    def _cold_nominal(self, g: GridReference):
        xbar = g.states.copy()
        xbar[0] = g.x0
        return xbar, nominal_inputs(xbar, self.cfg)

    # ---------------------------------------------------------------- solve
    def solve(self, reference: Reference, initial_state: InitialState) -> MPCResult:
        return guarded_solve(self._solve, self.reset, "OSQP", reference, initial_state, self.cfg)

    def _solve(self, g: GridReference, t0: float) -> MPCResult:
        c, N = self.cfg, self.N
        xbar, ubar, dz0, y0 = self._nominal(g)
        iters, passes, status = 0, 0, "unsolved"
        ulo, uhi = np.array([-c.jerk_max, -c.delta_rate_max]), np.array([c.jerk_max, c.delta_rate_max])
        while True:
            self._load(g, xbar, ubar)
            if dz0 is None:
                dz0, y0 = np.zeros(self.nz), np.zeros(self.m)
            self.solver.warm_start(x=dz0, y=y0)
            res = self.solver.solve(raise_error=False)
            passes += 1
            iters += int(res.info.iter)
            status = str(res.info.status)
            x = res.x
            if x is None or not np.all(np.isfinite(x)) or status not in _OK_STATUS:
                self.reset()
                return fallback(g, c, status=status, iterations=iters, sqp_passes=passes,
                                solve_time_s=time.perf_counter() - t0, message=f"OSQP: {status}")
            X = x[:self.nX].reshape(N + 1, 6) + xbar
            U = np.clip(x[self.nX:self.o_lat].reshape(N, 2) + ubar, ulo, uhi)
            roll = chain(g.x0, U, c.dt, c.vehicle.wheelbase)
            gap = float(np.sqrt(np.max(((roll[:, :2] - X[:, :2]) ** 2).sum(1))))
            if gap <= c.sqp_gap_m or passes >= c.sqp_max_passes:
                break
            # relinearise about the dynamically consistent rollout of this solution: primal deviation 0
            xbar, ubar = roll, U
            dz0 = np.zeros(self.nz); dz0[self.o_lat:] = x[self.o_lat:]
            y0 = res.y
        self._prev = (U, x, res.y)
        return finalize(g.x0, U, g, c, states=roll, target=X, status=status,
                        success=status in ("solved", "solved inaccurate"),
                        iterations=iters, solve_time_s=time.perf_counter() - t0, sqp_passes=passes,
                        message=f"gap {gap:.3f} m")


