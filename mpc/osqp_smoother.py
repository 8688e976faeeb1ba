"""LTV-QP smoother on OSQP (DESIGN §6).

Decision variables are deviations from a nominal trajectory, so the numbers OSQP sees are small and well
scaled: z = [dX_0..dX_N (6 each), dU_0..dU_{N-1} (2 each), lat/yaw-rate slacks (N+1 each), yaw-accel slacks
(N), one stop slack]. The nominal is the re-timed reference on a cold start and the previous solution shifted
by the call period and rolled out from the new state on a warm start (dynamically consistent, so the first
linearisation is usually good enough: no second SQP pass); the rollout of a solution is the nominal of a
second pass, run only when the linearisation gap exceeds `sqp_gap_m`.

The sparsity pattern depends only on N: the OSQP problem is set up once, and each solve writes the
time-varying entries into copies of the CSC data and bound templates through index maps computed at build
time, then calls `update` (a numeric refactorisation, no symbolic one). The writes are compiled loops over
the knots (`align2act.core.jit`): on 16 knots the tens of numpy calls of a vectorised form cost more than
the solve. Primal and dual warm starts are both shifted in time with precomputed interpolation maps.
"""
from __future__ import annotations

import time

import numpy as np
import osqp
import scipy.sparse as sp

from align2act.core.jit import jit

from .common import fallback, finalize, guarded_solve, nominal_inputs, project_inputs
from .config import MPCConfig
from .model import JAC_VAR, chain, jac_const, step_partials
from .reference import GridReference, prepare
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


@jit
def _shift_into(src, dest, i0, i1, w, out):
    """out[dest] = (1 - w) src[i0] + w src[i1]: a block shifted in time by a `_shift_map`."""
    for n in range(dest.size):
        out[dest[n]] = (1.0 - w[n]) * src[i0[n]] + w[n] * src[i1[n]]


@jit
def _nominal_rows(xbar, ubar, x0, F, D, h, r_box, r_bern, r_inp, a_dyn, Ax, l, u):
    """The rows that hold the nominal itself: the linearised dynamics (the step Jacobian's varying entries
    -D (N, 17) into Ax at `a_dyn` (17, N); right-hand sides x0 - xbar_0 and F_k - xbar_{k+1}, F (N, 6) the
    step from the nominal), and the box, Bernstein and input bounds shifted by the nominal (the templates
    l, u hold the absolute box and input bounds)."""
    n = ubar.shape[0]
    for i in range(6):
        l[i] = u[i] = x0[i] - xbar[0, i]
    for k in range(n):
        for i in range(6):
            l[6 * (k + 1) + i] = u[6 * (k + 1) + i] = F[k, i] - xbar[k + 1, i]
        for i in range(17):
            Ax[a_dyn[i, k]] = -D[k, i]
    for k in range(n + 1):
        for i in range(3):
            l[r_box + 3 * k + i] -= xbar[k, 3 + i]
            u[r_box + 3 * k + i] -= xbar[k, 3 + i]
    l[r_bern] = -INF  # v_0 + a_0 dt/2 is fixed by the initial state
    for k in range(1, n):
        l[r_bern + k] = -(xbar[k, 3] + (0.5 * h) * xbar[k, 4])
    for k in range(n):
        for j in range(2):
            l[r_inp + 2 * k + j] -= ubar[k, j]
            u[r_inp + 2 * k + j] -= ubar[k, j]


@jit
def _soft_rows(xbar, ubar, L, lat_max, yr_max, ya_max, r_lat, r_yr, r_ya, a_lat, a_yr, a_ya, Ax, l, u):
    """The soft bounds linearised about the nominal, two rows each (g - s <= b, g + s >= -b): lateral
    acceleration v^2 tan(delta) / L and yaw rate v tan(delta) / L per knot, yaw acceleration
    (a tan(delta) + v delta_rate sec^2(delta)) / L per step. Gradients into Ax at `a_lat`, `a_yr` (side, [v,
    delta], K) and `a_ya` (side, [v, a, delta, delta_rate], N); the bounds less g at the nominal into u, l."""
    n = ubar.shape[0]
    for k in range(n + 1):
        v, a, d = xbar[k, 3], xbar[k, 4], xbar[k, 5]
        tn = np.tan(d)
        sec2 = 1.0 + tn * tn
        lat_v, lat_d = 2.0 * v * tn / L, v * v * sec2 / L
        yr_v, yr_d = tn / L, v * sec2 / L
        for side in range(2):
            Ax[a_lat[side, 0, k]], Ax[a_lat[side, 1, k]] = lat_v, lat_d
            Ax[a_yr[side, 0, k]], Ax[a_yr[side, 1, k]] = yr_v, yr_d
        lat_g, yr_g = v * v * tn / L, v * tn / L
        u[r_lat + 2 * k], l[r_lat + 2 * k + 1] = lat_max - lat_g, -lat_max - lat_g
        u[r_yr + 2 * k], l[r_yr + 2 * k + 1] = yr_max - yr_g, -yr_max - yr_g
        if k < n:
            r = ubar[k, 1]
            grad = (r * sec2 / L, tn / L, (a * sec2 + 2.0 * v * r * sec2 * tn) / L, v * sec2 / L)
            for side in range(2):
                for i in range(4):
                    Ax[a_ya[side, i, k]] = grad[i]
            ya_g = (a * tn + v * r * sec2) / L
            u[r_ya + 2 * k], l[r_ya + 2 * k + 1] = ya_max - ya_g, -ya_max - ya_g


@jit
def _cost_terms(xbar, ubar, ref, wk, diag_x, diag_u, w_lon, w_lat, p_pos, Px, q):
    """The tracking cost about the nominal: per knot the position-error block weighted w_lon along and w_lat
    across the reference heading (2 M, M = wk R diag(w_lon, w_lat) R^T; into Px at `p_pos` (3, K): xx, yy,
    xy), and the linear term q = 2 W e of the error e = xbar - ref (acceleration absolute: e_a = a)."""
    n = ubar.shape[0]
    for k in range(n + 1):
        ct, st = np.cos(ref[k, 2]), np.sin(ref[k, 2])
        mxx = wk[k] * (w_lon * ct * ct + w_lat * st * st)
        myy = wk[k] * (w_lon * st * st + w_lat * ct * ct)
        mxy = wk[k] * (w_lon - w_lat) * ct * st
        Px[p_pos[0, k]], Px[p_pos[1, k]], Px[p_pos[2, k]] = 2.0 * mxx, 2.0 * myy, 2.0 * mxy
        ex, ey = xbar[k, 0] - ref[k, 0], xbar[k, 1] - ref[k, 1]
        q[6 * k] = 2.0 * (mxx * ex + mxy * ey)
        q[6 * k + 1] = 2.0 * (myy * ey + mxy * ex)
        for i in range(2, 6):
            e = xbar[k, i] if i == 4 else xbar[k, i] - ref[k, i]
            q[6 * k + i] = 2.0 * diag_x[k, i] * e
    o = 6 * (n + 1)
    for k in range(n):
        for j in range(2):
            q[o + 2 * k + j] = 2.0 * (diag_u[k, j] * ubar[k, j])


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
        const = []  # (block, value) written once; the varying blocks are kept by name (their dest arrays)
        # dynamics: rows 0..5 initial condition, rows 6(k+1)+i for step k
        const.append((A.add(np.arange(6), ix(0, np.arange(6))), 1.0))
        const.append((A.add(6 + np.arange(6 * N), 6 + np.arange(6 * N)), 1.0))
        # step Jacobian: varying entries (model.JAC_VAR, written every solve) and constants (once)
        col = lambda k, jc: ix(k, jc) if jc < 6 else iu(k, jc - 6)
        dyn = [A.add(6 * (kn + 1) + rr, col(kn, cc)) for rr, cc in JAC_VAR]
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
        soft = {}  # [side][d/dv, d/d delta] blocks of the lateral-acceleration and yaw-rate rows
        for name, o_s, cnt in (("lat", self.o_lat, K), ("yr", self.o_yr, K)):
            soft[name] = []
            for side in (0, 1):
                rr = row + 2 * np.arange(cnt) + side
                soft[name].append([A.add(rr, ix(np.arange(cnt), 3)), A.add(rr, ix(np.arange(cnt), 5))])
                const.append((A.add(rr, o_s + np.arange(cnt)), -1.0 if side == 0 else 1.0))
            row += 2 * cnt
        self.r_yr = self.r_lat + 2 * K
        self.r_ya = row
        ya = []  # [side][d/dv, d/da, d/d delta, d/d delta_rate]
        for side in (0, 1):
            rr = row + 2 * kn + side
            ya.append([A.add(rr, col) for col in (ix(kn, 3), ix(kn, 4), ix(kn, 5), iu(kn, 1))])
            const.append((A.add(rr, self.o_ya + kn), -1.0 if side == 0 else 1.0))
        row += 2 * N
        self.r_stop = row  # n . p_k - s_stop <= n . p_stop, k = 1..N
        stop = [A.add(row + kn, ix(kn + 1, 0)), A.add(row + kn, ix(kn + 1, 1))]
        const.append((A.add(row + kn, np.full(N, self.o_stop)), -1.0))
        row += N
        self.m = row
        self.A = A.build((self.m, self.nz))
        self.Ax0 = np.zeros(self.A.nnz)
        for b, val in const:
            self.Ax0[A.dest[b]] = val
        # positions in A's CSC data of the varying entries, by block: (17, N), (2, 2, K) twice, (2, 4, N), (2, N)
        dest = lambda blocks: np.array([[A.dest[b] for b in side] for side in blocks])
        self._A_dyn = np.array([A.dest[b] for b in dyn])
        self._A_lat, self._A_yr, self._A_ya = dest(soft["lat"]), dest(soft["yr"]), dest(ya)
        self._A_stop = np.array([A.dest[b] for b in stop])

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
        self._P_pos = np.array([P.dest[pd][ix(kk, 0)], P.dest[pd][ix(kk, 1)], P.dest[pc]])  # (3, K): xx, yy, xy
        self.q0 = np.zeros(self.nz)
        self.q0[self.o_lat:self.o_stop] = c.w_slack_l1
        self.q0[self.o_stop] = c.w_stop_l1

        # bound templates: the box and input rows hold the absolute bounds (a solve subtracts the nominal),
        # the slack rows 0, the rest infinities or overwritten every solve
        self.l0 = np.full(self.m, -INF); self.u0 = np.full(self.m, INF)
        box_l = np.tile([c.v_min, c.a_min, -c.delta_max], (K, 1)); box_l[0] = -INF
        box_u = np.tile([INF, c.a_max, c.delta_max], (K, 1)); box_u[0] = INF
        self.l0[self.r_box:self.r_bern] = box_l.ravel(); self.u0[self.r_box:self.r_bern] = box_u.ravel()
        self.l0[self.r_inp:self.r_slk] = np.tile([-c.jerk_max, -c.delta_rate_max], N)
        self.u0[self.r_inp:self.r_slk] = np.tile([c.jerk_max, c.delta_rate_max], N)
        self.l0[self.r_slk:self.r_slk + ns] = 0.0
        self._u_lo, self._u_hi = np.array([-c.jerk_max, -c.delta_rate_max]), np.array([c.jerk_max, c.delta_rate_max])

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
        self._ushift = _shift_map(N, 2, 0, frac)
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
        # the compiled solver under osqp's Python class (osqp 1.x), updated and solved directly by _load and
        # _run; None: the public calls (another osqp version, or a test comparing the two)
        native = getattr(self.solver, "_solver", None)
        self._native = native if all(hasattr(native, f) for f in ("update_data_vec", "update_data_mat", "warm_start",
                                                                   "solve", "info", "solution")) else None
        self._ready_kernels()

    def _ready_kernels(self):
        """Compile (or load from numba's cache) the loops that a first, cold solve may not reach: the warm
        start's time shifts, the projection onto the hard bounds, a reference kept as it is. A planner's
        warm-up runs one cold step before any timed one (align2act/sim/warmup.py); this makes it cover the
        rest. The solver and the warm start are left untouched."""
        c = self.cfg
        _shift_into(np.zeros(self.nz), *self._zshift, np.zeros(self.nz))
        g = self._cruise_grid(10.0)
        u = nominal_inputs(g.states, c)
        finalize(g.x0, u, g, c, status="", success=True, iterations=0, solve_time_s=0.0, sqp_passes=0)
        project_inputs(g.x0, u, c, target=g.states)
        prepare(Reference(g.times[1:], g.states[1:, :3]), InitialState(0.0, 0.0, 0.0, 10.0), c)

    def _cruise_grid(self, v: float) -> GridReference:
        t = np.arange(self.N + 1) * self.cfg.dt
        st = np.zeros((self.N + 1, 6)); st[:, 0] = v * t; st[:, 3] = v
        return GridReference(times=t, states=st, x0=st[0].copy())

    def reset(self) -> None:
        """Forget the warm start (OSQP keeps the step size rho it adapted; resetting it measured no better)."""
        self._prev = None  # (U_abs (N, 2), z (nz,), y (m,)) of the last solve

    # ---------------------------------------------------------------- assembly
    def _assemble(self, g: GridReference, xbar: np.ndarray, ubar: np.ndarray):
        """QP data (Px, Ax, q, l, u) for deviations from the nominal (xbar (N+1, 6), ubar (N, 2)): copies of
        the templates with the varying entries written by the compiled loops below (tens of numpy calls on
        16-row arrays cost most of a solve)."""
        c = self.cfg
        L = c.vehicle.wheelbase
        xbar = np.ascontiguousarray(xbar, dtype=float)
        ubar = np.ascontiguousarray(ubar, dtype=float)
        ref = np.ascontiguousarray(g.states, dtype=float)
        x0 = np.ascontiguousarray(g.x0, dtype=float)
        F, D = step_partials(xbar[:-1], ubar, c.dt, L)
        Ax, l, u = self.Ax0.copy(), self.l0.copy(), self.u0.copy()
        _nominal_rows(xbar, ubar, x0, F, D, float(c.dt), self.r_box, self.r_bern, self.r_inp, self._A_dyn, Ax, l, u)
        _soft_rows(xbar, ubar, float(L), float(c.lat_accel_max), float(c.yaw_rate_max), float(c.yaw_accel_max),
                   self.r_lat, self.r_yr, self.r_ya, self._A_lat, self._A_yr, self._A_ya, Ax, l, u)
        if g.stop_normal is not None:
            Ax[self._A_stop[0]], Ax[self._A_stop[1]] = g.stop_normal[0], g.stop_normal[1]
            bound = g.stop_point @ g.stop_normal - xbar[1:, :2] @ g.stop_normal
            u[self.r_stop:self.r_stop + self.N] = np.where(g.stop_active[1:], bound, INF)
        # (no stop: the stop rows' entries stay 0 and their bounds INF, as in the templates)
        Px, q = self.Px0.copy(), self.q0.copy()
        _cost_terms(xbar, ubar, ref, self.wk, self.diagX, self.diagU, float(c.w_lon), float(c.w_lat), self._P_pos,
                    Px, q)
        return Px, Ax, q, l, u

    def _load(self, g, xbar, ubar):
        Px, Ax, q, l, u = self._assemble(g, xbar, ubar)
        native = self._native
        if native is None:
            self.solver.update(Px=Px, Ax=Ax, q=q, l=l, u=u)
            return
        # what OSQP.update does with these arguments, in its order, less its bookkeeping for derivatives (which
        # this smoother never asks for): about 50 us a call, a third of the update on this problem
        np.maximum(l, -INF, out=l)
        np.minimum(u, INF, out=u)
        native.update_data_vec(q=q, l=l, u=u)
        native.update_data_mat(P_x=Px, P_i=None, A_x=Ax, A_i=None)

    # ---------------------------------------------------------------- warm start
    def _nominal(self, g: GridReference):
        """Nominal (xbar, ubar) and warm start (dz, y). Cold: the reference (its own implied inputs), no
        warm start. Warm: the previous inputs shifted by the call period and rolled out from the new initial
        state; slacks and duals shifted alike."""
        c = self.cfg
        if not (c.warm_start and self._prev is not None):
            return self._cold_nominal(g) + (None, None)
        U, z, y = self._prev
        ubar = np.empty_like(U)
        _shift_into(U.reshape(-1), *self._ushift, ubar.reshape(-1))
        np.minimum(np.maximum(ubar, self._u_lo, out=ubar), self._u_hi, out=ubar)
        xbar = chain(g.x0, ubar, c.dt, c.vehicle.wheelbase)
        dest, i0, i1, w = self._zshift
        dz = np.zeros(self.nz)
        _shift_into(z, dest, i0, i1, w, dz)
        dz[self.o_stop] = z[self.o_stop]
        dest, i0, i1, w = self._yshift
        y0 = np.zeros(self.m)
        _shift_into(y, dest, i0, i1, w, y0)
        y0[self._r_stop_slack] = y[self._r_stop_slack]
        if not np.isfinite(xbar).all():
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

    def _run(self, dz0: np.ndarray, y0: np.ndarray) -> tuple[str, int, np.ndarray | None, np.ndarray | None]:
        """One OSQP solve from the warm start (dz0, y0): status, iterations, primal x and dual y. With the
        compiled solver the calls OSQP.warm_start and OSQP.solve make, less the namespace of every info field
        that solve builds for each call (about 30 us of 300 on this problem)."""
        native = self._native
        if native is None:
            self.solver.warm_start(x=dz0, y=y0)
            res = self.solver.solve(raise_error=False)
            return str(res.info.status), int(res.info.iter), res.x, res.y
        native.warm_start(dz0, y0)
        native.solve()
        info, sol = native.info, native.solution
        return str(info.status), int(info.iter), sol.x, sol.y

    def _solve(self, g: GridReference, t0: float) -> MPCResult:
        c, N = self.cfg, self.N
        xbar, ubar, dz0, y0 = self._nominal(g)
        iters, passes, status = 0, 0, "unsolved"
        while True:
            self._load(g, xbar, ubar)
            if dz0 is None:
                dz0, y0 = np.zeros(self.nz), np.zeros(self.m)
            status_i, iters_i, x, y = self._run(dz0, y0)
            passes += 1
            iters += iters_i
            status = status_i
            if x is None or not np.isfinite(x).all() or status not in _OK_STATUS:
                self.reset()
                return fallback(g, c, status=status, iterations=iters, sqp_passes=passes,
                                solve_time_s=time.perf_counter() - t0, message=f"OSQP: {status}")
            X = x[:self.nX].reshape(N + 1, 6) + xbar
            U = x[self.nX:self.o_lat].reshape(N, 2) + ubar
            np.minimum(np.maximum(U, self._u_lo, out=U), self._u_hi, out=U)  # np.clip, without its overhead
            roll = chain(g.x0, U, c.dt, c.vehicle.wheelbase)
            err = roll[:, :2] - X[:, :2]
            err *= err
            gap = float(np.sqrt((err[:, 0] + err[:, 1]).max()))
            if gap <= c.sqp_gap_m or passes >= c.sqp_max_passes:
                break
            # relinearise about the dynamically consistent rollout of this solution: primal deviation 0
            xbar, ubar = roll, U
            dz0 = np.zeros(self.nz); dz0[self.o_lat:] = x[self.o_lat:]
            y0 = y
        self._prev = (U, x, y)
        return finalize(g.x0, U, g, c, states=roll, target=X, status=status,
                        success=status in ("solved", "solved inaccurate"),
                        iterations=iters, solve_time_s=time.perf_counter() - t0, sqp_passes=passes,
                        message=f"gap {gap:.3f} m")


