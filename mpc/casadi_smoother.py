"""CasADi NLP smoother: multiple shooting with the exact nonlinear step (model.step), IPOPT or fatrop.

Same cost, bounds and slacks as the OSQP QP, so the two back-ends reach the same plan on feasible references.
Variables are stage-ordered [X_0, U_0, X_1, U_1, ..., X_N] with U_k = [jerk, delta_rate, s_lat, s_yawrate,
s_yawacc, s_stop], and every constraint of stage k involves only X_k, U_k (soft limits on knot k+1 are written
through F(X_k, U_k)), so fatrop's automatic structure detection applies.
"""
from __future__ import annotations

import time
from types import SimpleNamespace

import casadi as ca
import numpy as np

from .common import fallback, finalize, guarded_solve, nominal_inputs
from .config import MPCConfig
from .model import discrete
from .reference import GridReference
from .types import InitialState, MPCResult, Reference

CA_OPS = SimpleNamespace(cos=ca.cos, sin=ca.sin, tan=ca.tan)
BIG = 1e6
NU = 6


class CasadiSmoother:
    """Persistent CasADi NLP (built once per config), warm-started from the previous solution."""

    def __init__(self, config: MPCConfig | None = None):
        self.cfg = config or MPCConfig(backend="ipopt")
        if self.cfg.backend not in ("ipopt", "fatrop"):
            raise ValueError(f"CasadiSmoother: backend must be 'ipopt' or 'fatrop', got {self.cfg.backend!r}")
        if self.cfg.backend == "fatrop" and not ca.has_nlpsol("fatrop"):
            raise ValueError("CasadiSmoother: this casadi build has no fatrop plugin")
        self.N = self.cfg.n_steps
        self._build()
        self.reset()

    def reset(self) -> None:
        self._prev = None

    def _build(self):
        c, N = self.cfg, self.N
        L, dt = c.vehicle.wheelbase, c.dt
        K = N + 1
        X = [ca.SX.sym(f"X{k}", 6) for k in range(K)]
        U = [ca.SX.sym(f"U{k}", NU) for k in range(N)]
        p_x0 = ca.SX.sym("x0", 6)
        p_ref = ca.SX.sym("ref", 6, K)  # x, y, psi, v, a(unused), delta
        p_n = ca.SX.sym("n", 2)
        p_b = ca.SX.sym("b", N)  # stop bound for knot k+1
        w, g, lbg, ubg, eq = [], [], [], [], []
        J = 0
        sc = dt / 0.1

        def add(expr, lo, hi):
            n = expr.shape[0]
            g.append(expr); lbg.extend([lo] * n if np.isscalar(lo) else list(lo))
            ubg.extend([hi] * n if np.isscalar(hi) else list(hi))
            eq.extend([lo == hi] * n if np.isscalar(lo) else [a == b for a, b in zip(lo, hi)])

        for k in range(N):
            xk, uk = X[k], U[k]
            w += [xk, uk]
            f = ca.vertcat(*discrete(tuple(xk[i] for i in range(6)), (uk[0], uk[1]), dt, L, 1, CA_OPS))
            if k == 0:
                add(xk - p_x0, 0.0, 0.0)
            add(X[k + 1] - f, 0.0, 0.0)  # gap closing first: the stage layout fatrop's detection expects
            if k > 0:
                add(xk[3] + 0.5 * dt * xk[4], 0.0, ca.inf)
            tn = ca.tan(f[5])
            lat = f[3] ** 2 * tn / L
            yr = f[3] * tn / L
            ya = (xk[4] * ca.tan(xk[5]) + xk[3] * uk[1] / ca.cos(xk[5]) ** 2) / L
            for expr, s, b in ((lat, uk[2], c.lat_accel_max), (yr, uk[3], c.yaw_rate_max),
                               (ya, uk[4], c.yaw_accel_max)):
                add(expr - s, -ca.inf, b)
                add(expr + s, -b, ca.inf)
            add(p_n[0] * f[0] + p_n[1] * f[1] - uk[5] - p_b[k], -ca.inf, 0.0)
            # cost of knot k+1 and of the inputs/slacks of stage k
            r = p_ref[:, k + 1]
            wk = sc * (c.w_terminal if k == N - 1 else 1.0)
            ex, ey = f[0] - r[0], f[1] - r[1]
            ct, st = ca.cos(r[2]), ca.sin(r[2])
            elon, elat = ct * ex + st * ey, -st * ex + ct * ey
            xn = X[k + 1]
            J += wk * (c.w_lon * elon ** 2 + c.w_lat * elat ** 2 + c.w_heading * (xn[2] - r[2]) ** 2
                       + c.w_speed * (xn[3] - r[3]) ** 2 + c.w_accel * xn[4] ** 2 + c.w_steer * (xn[5] - r[5]) ** 2)
            J += sc * (c.w_jerk * uk[0] ** 2 + c.w_steer_rate * uk[1] ** 2)
            J += c.w_slack_l2 * ca.sumsqr(uk[2:6]) + c.w_slack_l1 * ca.sum1(uk[2:5]) + c.w_stop_l1 * uk[5]
        w.append(X[N])
        nlp = {"x": ca.vertcat(*w), "f": J, "g": ca.vertcat(*g),
               "p": ca.vertcat(p_x0, ca.vec(p_ref), p_n, p_b)}
        self.lbg, self.ubg = np.array(lbg, float), np.array(ubg, float)
        # variable bounds
        lx, ux = [], []
        for k in range(N):
            if k == 0:
                lx += [-BIG] * 6; ux += [BIG] * 6
            else:
                lx += [-BIG, -BIG, -BIG, c.v_min, c.a_min, -c.delta_max]
                ux += [BIG, BIG, BIG, BIG, c.a_max, c.delta_max]
            lx += [-c.jerk_max, -c.delta_rate_max, 0, 0, 0, 0]; ux += [c.jerk_max, c.delta_rate_max, BIG, BIG, BIG, BIG]
        lx += [-BIG, -BIG, -BIG, c.v_min, c.a_min, -c.delta_max]; ux += [BIG, BIG, BIG, BIG, c.a_max, c.delta_max]
        self.lbx, self.ubx = np.array(lx), np.array(ux)
        opts = {"print_time": False, "error_on_fail": False}
        if c.jit:
            opts.update({"jit": True, "compiler": "shell", "jit_options": {"flags": ["-O2"]}})
        if c.backend == "ipopt":
            opts["ipopt"] = {"print_level": 0, "sb": "yes", "max_iter": c.nlp_max_iter, "tol": c.nlp_tol,
                             "max_wall_time": max(c.time_limit_s * 20, 0.5)}
        else:
            opts.update({"structure_detection": "auto", "equality": eq, "expand": True,
                         "fatrop": {"print_level": 0, "max_iter": c.nlp_max_iter, "tol": c.nlp_tol}})
        self.solver = ca.nlpsol("mpc", c.backend, nlp, opts)
        self.nw = nlp["x"].shape[0]

    def _pack(self, X, U):
        N = self.N
        w = np.empty(self.nw)
        st = 6 + NU
        for k in range(N):
            w[k * st:k * st + 6] = X[k]; w[k * st + 6:(k + 1) * st] = U[k]
        w[N * st:] = X[N]
        return w

    def _unpack(self, w):
        N, st = self.N, 6 + NU
        body = w[:N * st].reshape(N, st)
        X = np.vstack([body[:, :6], w[N * st:][None]])
        return X, body[:, 6:]

    def solve(self, reference: Reference, initial_state: InitialState) -> MPCResult:
        return guarded_solve(self._solve, self.reset, "CasADi", reference, initial_state, self.cfg)

    def _solve(self, g: GridReference, t0: float) -> MPCResult:
        c, N = self.cfg, self.N
        ref = g.states.copy()
        n = g.stop_normal if g.stop_normal is not None else np.zeros(2)
        b = np.full(N, BIG)
        if g.stop_normal is not None:
            b = np.where(g.stop_active[1:], g.stop_point @ g.stop_normal, BIG)
        p = np.concatenate([g.x0, ref.T.ravel(order="F"), n, b])
        if c.warm_start and self._prev is not None:
            X, U = self._prev
            sh = int(round(c.call_period_s / c.dt))
            if sh > 0:
                X = np.vstack([X[sh:], np.repeat(X[-1:], sh, 0)]); U = np.vstack([U[sh:], np.repeat(U[-1:], sh, 0)])
            X = X.copy(); X[0] = g.x0
        else:
            X = ref.copy(); X[0] = g.x0
            U = np.zeros((N, NU)); U[:, :2] = nominal_inputs(X, c)
        sol = self.solver(x0=self._pack(X, U), p=p, lbx=self.lbx, ubx=self.ubx, lbg=self.lbg, ubg=self.ubg)
        st = self.solver.stats()
        status = str(st.get("return_status", "unknown"))
        if st.get("success", False) and c.backend == "fatrop":
            status = "Solve_Succeeded"  # fatrop reports a numeric code
        iters = int(st.get("iter_count", 0))
        w = np.asarray(sol["x"]).ravel()
        ok = bool(st.get("success", False))
        acceptable = ok or status in ("Solved_To_Acceptable_Level", "Maximum_Iterations_Exceeded")
        if not np.all(np.isfinite(w)) or not acceptable:
            self.reset()
            return fallback(g, c, status=status, iterations=iters, sqp_passes=1,
                            solve_time_s=time.perf_counter() - t0, message=f"{c.backend}: {status}")
        X, U = self._unpack(w)
        self._prev = (X, U)
        return finalize(g.x0, U[:, :2], g, c, status=status, success=ok, iterations=iters,
                        solve_time_s=time.perf_counter() - t0, sqp_passes=1, message=c.backend)
