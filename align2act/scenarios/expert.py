"""The logged human-like expert ego: a previewing, jerk-limited speed profile along a path.

Not IDM: the expert knows the scenario's future (as a human anticipates it), so its speed profile is the
solution of a small quadratic programme over the whole log — track a personal desired speed (a fraction of
the limit with a slow drift), keep acceleration and jerk small, never exceed the limit or the curvature
speed, stay behind a lead with a personal time headway, and stop before stop lines / yield zones when told
to. Each scenario samples its own `Driver` (desired speed, comfort, headway, margins), so two scenarios of
one type drive differently. Piecewise-jerk formulation (as Apollo's speed optimiser), solved with OSQP on
knots every 0.5 s and evaluated exactly (piecewise-cubic s) at the log's 0.1 s; full stops are solved as
separate legs (to the stop, held, from rest), which ADMM handles far faster than long v = 0 stretches.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import osqp
import scipy.sparse as sp

from ..types import EGO_STATE_DIM, EgoIndex
from .paths import ArcPath

OSQP_SETTINGS = dict(verbose=False, eps_abs=1e-5, eps_rel=1e-5, max_iter=20000, polishing=True)


class ScenarioGenerationError(RuntimeError):
    """A generated scenario that cannot be built or fails its checks (the generator retries)."""


@dataclass(frozen=True)
class Driver:
    """A human driver's personality; every bound is inside nuPlan's comfort limits with margin."""

    desired_factor: float = 0.95  # desired speed as a fraction of the limit
    accel_max: float = 1.6  # m/s^2
    decel_max: float = 2.8  # m/s^2 (comfortable braking bound of the QP)
    jerk_max: float = 2.2  # m/s^3 (nuPlan lon jerk bound 4.13)
    lat_accel_max: float = 2.5  # m/s^2 (nuPlan 4.89)
    yaw_rate_max: float = 0.6  # rad/s (nuPlan 0.95)
    headway: float = 1.6  # s
    min_gap: float = 3.0  # m, bumper to bumper when stopped
    stop_margin: float = 1.5  # m, front bumper to the stop line
    w_speed: float = 1.0
    w_accel: float = 2.0
    w_jerk: float = 4.0
    wobble_amp: float = 0.02  # relative amplitude of the desired-speed drift
    wobble_period: float = 9.0  # s
    wobble_phase: float = 0.0

    @classmethod
    def sample(cls, rng: np.random.Generator, **overrides) -> Driver:
        d = dict(desired_factor=rng.uniform(0.88, 0.99), accel_max=rng.uniform(1.2, 1.9),
                 decel_max=rng.uniform(2.4, 3.2), jerk_max=rng.uniform(1.6, 2.6), lat_accel_max=rng.uniform(2.0, 2.8),
                 headway=rng.uniform(1.3, 2.2), min_gap=rng.uniform(2.5, 4.0), stop_margin=rng.uniform(1.0, 2.5),
                 w_speed=1.0, w_accel=rng.uniform(1.0, 4.0), w_jerk=rng.uniform(2.0, 8.0),
                 wobble_amp=rng.uniform(0.0, 0.03), wobble_period=rng.uniform(6.0, 14.0),
                 wobble_phase=rng.uniform(0.0, 2 * np.pi))
        d.update(overrides)
        return cls(**d)


def curvature_speed_limit(path: ArcPath, limits: np.ndarray, driver: Driver, window: float = 8.0) -> np.ndarray:
    """Max speed `(P,)` on the path grid: the lane limit, lateral acceleration and yaw rate; widened by
    `window` m each way so a slightly different arrival time still respects it."""
    k = np.maximum(np.abs(path.kappa), 1e-6)
    v = np.minimum(limits, np.minimum(np.sqrt(driver.lat_accel_max / k), driver.yaw_rate_max / k))
    step = max(path.s[1] - path.s[0], 1e-3) if len(path.s) > 1 else 1.0
    w = int(np.ceil(window / step))
    if w > 0:
        from scipy.ndimage import minimum_filter1d
        v = minimum_filter1d(v, size=2 * w + 1, mode="nearest")
    return v


END_SETTLE = 30  # frames at the end of the window kept under the start speed (end_speed)
COARSE = 5  # knots every COARSE frames: the QP is solved at 0.5 s and evaluated exactly at 0.1 s


def plan_speed(path: ArcPath, limits: np.ndarray, n: int, dt: float, v0: float, driver: Driver,
               s_upper: np.ndarray | None = None, lead_upper: np.ndarray | None = None,
               a0: float = 0.0, v_desired: float | np.ndarray | None = None, iterations: int = 2, s0: float = 0.0,
               end_speed: tuple[int, int, float] | None = None, rest: list[tuple[int, int]] = (),
               stop_at_end: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Speed profile over `n` frames: returns s, v, a `(n,)` (rear axle arc length along `path`).

    limits: `(P,)` speed limit on the path grid; s_upper: `(n,)` hard upper bound on s (stop lines,
    yield zones; inf = none); lead_upper: `(n,)` bound on s + headway * v (lead vehicle; inf = none);
    v_desired: the speed the driver wants (default: desired_factor x the limit under it); `s0`: the
    start's arc length (bounds and the returned s are absolute); end_speed: (k_start, k_end, drop) asks
    v <= v[k_start] - drop over the 3 s up to frame k_end: the log-replay tracker lags a log that ends faster than it
    started by about 0.1 s x the speed gain, so windows that need not speed up are made not to.
    rest: frame windows [(k_a, k_b), ...] in which the expert is at rest (a full stop for a pedestrian, a
    queue that has stopped); infeasible ones fail the solve and the draft is retried.

    The QP (piecewise-linear acceleration, so piecewise-constant jerk) is solved on knots every COARSE
    frames and evaluated exactly in between; bounds on a knot are the tightest of its neighbouring frames."""
    vmax_grid = curvature_speed_limit(path, limits, driver)
    t_all = np.arange(n) * dt
    wobble_all = 1.0 + driver.wobble_amp * np.sin(2 * np.pi * t_all / driver.wobble_period + driver.wobble_phase)
    s_up = np.full(n, np.inf) if s_upper is None else np.asarray(s_upper, float) - s0
    lead = np.full(n, np.inf) if lead_upper is None else np.asarray(lead_upper, float) - s0

    # feasibility repair: no bound closer than the hardest comfortable stop from the initial state
    # (a bound that the expert then cannot keep shows up as a failed check, and the draft is retried)
    s_brake = braking_distance(n, dt, v0, a0, driver)
    hard_lead = lead + driver.min_gap - 1.0  # bumper gap of at least 1 m, always
    s_up = np.minimum(s_up, hard_lead)
    # s never decreases, so a bound at a later frame binds every earlier frame too
    s_up = np.minimum.accumulate(s_up[::-1])[::-1]
    s_up = np.maximum(s_up, s_brake + 0.05)  # a little room: ADMM stalls on a one-point feasible set

    if v0 < 1e-3 and abs(a0) < 1e-9:
        # at rest and held (red light, yield): the expert simply waits; plan only from the release
        held = np.nonzero(s_up > 0.6)[0]
        k_go = int(held[0]) if len(held) else n
        k_go -= k_go % COARSE  # keep the knots on even frames (same bytes whatever the release)
        if k_go >= n - 4:
            return np.full(n, s0), np.zeros(n), np.zeros(n)
        if k_go > 0:
            vd = v_desired if v_desired is None or np.ndim(v_desired) == 0 else np.asarray(v_desired)[k_go:]
            es = None
            if end_speed is not None and end_speed[0] >= k_go:
                es = (end_speed[0] - k_go, end_speed[1] - k_go, end_speed[2])
            rest2 = [(a_ - k_go, b_ - k_go) for a_, b_ in rest if b_ >= k_go]
            s2, v2, a2 = plan_speed(path, limits, n - k_go, dt, 0.0, driver, s_up[k_go:] + s0,
                                    lead[k_go:] + s0, 0.0, vd, iterations, s0, es, rest2, stop_at_end)
            return (np.concatenate([np.full(k_go, s0), s2]), np.concatenate([np.zeros(k_go), v2]),
                    np.concatenate([np.zeros(k_go), a2]))

    rest = sorted((int(k_a), int(k_b)) for k_a, k_b in rest if k_b >= 0 and k_a < n)
    if rest and v0 > 0.0:
        # a full stop: plan up to the stop (ending at rest), hold, plan on from rest. Solving it as one QP
        # with v = 0 over the window is correct too, but ADMM converges very slowly on such stretches.
        k_a, k_b = rest[0]
        k_a = max(COARSE, k_a - k_a % COARSE)
        k_b = min(n - 1, max(k_b, k_a))
        k_b += (-k_b) % COARSE if k_b + (-k_b) % COARSE <= n - 1 else 0
        vd = v_desired if v_desired is None or np.ndim(v_desired) == 0 else np.asarray(v_desired)
        es1 = end_speed if end_speed is not None and end_speed[1] <= k_a else None
        s1, v1, a1 = plan_speed(path, limits, k_a + 1, dt, v0, driver, s_up[:k_a + 1] + s0, lead[:k_a + 1] + s0,
                                a0, vd if vd is None or np.ndim(vd) == 0 else vd[:k_a + 1], iterations, s0, es1,
                                (), stop_at_end=True)
        hold = k_b - k_a
        out_s, out_v, out_a = [s1, np.full(hold, s1[-1])], [v1, np.zeros(hold)], [a1, np.zeros(hold)]
        if k_b < n - 1:
            es2 = None
            if end_speed is not None and end_speed[0] >= k_b:
                es2 = (end_speed[0] - k_b, end_speed[1] - k_b, end_speed[2])
            s2, v2, a2 = plan_speed(path, limits, n - k_b, dt, 0.0, driver, s_up[k_b:] + s0, lead[k_b:] + s0, 0.0,
                                    vd if vd is None or np.ndim(vd) == 0 else vd[k_b:], iterations, float(s1[-1]),
                                    es2, [(x - k_b, y - k_b) for x, y in rest[1:]], stop_at_end)
            out_s.append(s2[1:]); out_v.append(v2[1:]); out_a.append(a2[1:])  # noqa: E702
        return np.concatenate(out_s)[:n], np.concatenate(out_v)[:n], np.concatenate(out_a)[:n]
    h = COARSE * dt
    m = (n - 1 + COARSE - 1) // COARSE + 1  # knots cover every frame
    kf = np.minimum(np.arange(m) * COARSE, n - 1)  # the frame of each knot
    pad = np.concatenate([s_up, np.full(COARSE, s_up[-1])])
    s_knot = np.min(np.stack([pad[np.clip(kf + o, 0, n + COARSE - 1)] for o in range(-COARSE + 1, COARSE)]), axis=0)
    padl = np.concatenate([lead, np.full(COARSE, lead[-1])])
    lead_knot = np.min(np.stack([padl[np.clip(kf + o, 0, n + COARSE - 1)] for o in range(-COARSE + 1, COARSE)]), axis=0)
    t = np.arange(m) * h
    wobble = wobble_all[kf]

    iv, ia = m, 2 * m
    nz = 4 * m  # s, v, a, headway slack
    d = sp.diags([-np.ones(m - 1), np.ones(m - 1)], [0, 1], shape=(m - 1, m))
    pa = 2 * driver.w_accel * sp.eye(m) + 2 * driver.w_jerk / h**2 * (d.T @ d)
    p = sp.block_diag([sp.csc_matrix((m, m)), 2 * driver.w_speed * sp.eye(m), pa, 2 * 5.0 * sp.eye(m)], format="csc")
    rows = [sp.eye(nz, format="csc")]
    # dynamics (linear a between knots): s' = s + v h + a h^2/3 + a' h^2/6 ; v' = v + (a + a') h/2
    e0 = sp.eye(m - 1, m, 0)
    e1 = sp.eye(m - 1, m, 1)
    zero = sp.csc_matrix((m - 1, m))
    rows.append(sp.hstack([e1 - e0, -h * e0, -(h**2 / 3) * e0 - (h**2 / 6) * e1, zero]))
    rows.append(sp.hstack([zero, e1 - e0, -(h / 2) * (e0 + e1), zero]))
    rows.append(sp.hstack([zero, zero, e1 - e0, zero]))  # jerk
    rows.append(sp.hstack([sp.eye(m), driver.headway * sp.eye(m), sp.csc_matrix((m, m)), -sp.eye(m)]))  # headway
    end_rows = []
    if end_speed is not None:
        k_a, k_b, drop = end_speed
        ja = min(m - 1, int(round(k_a / COARSE)))
        # over the window's last 3 s, so the tracker's transient has settled by its end
        for jb in range(max(ja + 1, (k_b - END_SETTLE) // COARSE), min(m - 1, -(-k_b // COARSE)) + 1):
            row = np.zeros(nz)
            row[iv + jb] += 1.0
            row[iv + ja] -= 1.0
            end_rows.append(row)
        # and not speeding up as the window opens (the tracker's lag builds fastest right at its start)
        for j in range(max(0, ja - 2), min(m, ja + 3)):
            row = np.zeros(nz)
            row[ia + j] = 1.0
            end_rows.append(row)
        rows.append(sp.csc_matrix(np.array(end_rows)))
    a_mat = sp.vstack(rows, format="csc")
    inf = np.inf

    rest_mask = np.zeros(m, bool)
    for k_a, k_b in rest:
        rest_mask[(kf >= k_a - COARSE) & (kf <= k_b + COARSE)] = True
    rest_mask[0] = rest_mask[0] and v0 <= 0.0
    s_guess = v0 * t
    prob = None
    for _ in range(iterations):
        vmax = np.interp(np.clip(s0 + s_guess, 0, path.length), path.s, vmax_grid)
        if v_desired is None:
            vref = driver.desired_factor * vmax * wobble
        else:
            vd_all = np.broadcast_to(np.asarray(v_desired, float), (n,))
            vref = np.minimum(vd_all[kf] * wobble, vmax)
        # a human wants no more speed than lets them stop comfortably at the next bound: keeps the
        # objective from pushing against held constraints (ADMM converges slowly on those)
        room = np.maximum(s_knot - s_guess, 0.0)
        vref = np.minimum(vref, np.sqrt(2.0 * 1.2 * room))
        # a little under the curve/limit bound: the exact in-between evaluation can bulge above a knot's
        vmax_b = np.maximum(vmax - 0.03, 0.0)
        vmax_b[0] = max(vmax_b[0], v0)
        vmax_b[rest_mask] = 0.0
        if stop_at_end:
            vmax_b[-1] = 0.0
        lo = np.concatenate([np.full(m, -inf), np.zeros(m), np.full(m, -driver.decel_max), np.zeros(m)])
        hi = np.concatenate([s_knot, vmax_b, np.full(m, driver.accel_max), np.full(m, inf)])
        lo[0], hi[0] = 0.0, 0.0
        lo[iv], hi[iv] = v0, v0
        lo[ia], hi[ia] = a0, a0
        if stop_at_end:
            lo[nz // 4 * 3 - 1], hi[nz // 4 * 3 - 1] = 0.0, 0.0  # at rest: no acceleration left
        dyn = np.zeros(2 * (m - 1))
        jerk = np.full(m - 1, driver.jerk_max * h)
        l_all = np.concatenate([lo, dyn, -jerk, np.full(m, -inf), np.full(len(end_rows), -inf)])
        u_all = np.concatenate([hi, dyn, jerk, lead_knot, _end_upper(end_rows, end_speed, ia)])
        q = np.concatenate([np.zeros(m), -2 * driver.w_speed * vref, np.zeros(m), np.zeros(m)])
        if prob is None:
            prob = osqp.OSQP()
            prob.setup(p, q, a_mat, l_all, u_all, **OSQP_SETTINGS)
        else:
            prob.update(q=q, l=l_all, u=u_all)
        res = prob.solve(raise_error=False)
        if res.info.status_val not in (1, 2):  # solved / solved inaccurate
            raise ScenarioGenerationError(f"expert speed profile: QP {res.info.status}")
        z = res.x
        s_guess = z[:m]
    s, v, a = _evaluate_knots(z[:m], z[iv:ia], z[ia:ia + m], h, n, COARSE)
    v = np.maximum(v, 0.0)
    s = s0 + np.maximum.accumulate(s)
    a = np.where((v < 1e-3) & (np.abs(a) < 0.05), 0.0, a)
    return s, v, a


def _end_upper(end_rows: list[np.ndarray], end_speed, ia: int) -> np.ndarray:
    """Upper bounds of the end-speed rows: -drop for the speed rows, 0 for the acceleration rows."""
    if not end_rows:
        return np.zeros(0)
    return np.array([0.0 if np.nonzero(r)[0][0] >= ia else -end_speed[2] for r in end_rows])


def _evaluate_knots(sk: np.ndarray, vk: np.ndarray, ak: np.ndarray, h: float, n: int, step: int
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """s, v, a `(n,)` at every frame of knots (s, v, a) `(m,)` h apart, acceleration linear in between."""
    j = np.minimum(np.arange(n) // step, len(sk) - 2)
    tau = np.arange(n) * (h / step) - j * h
    da = (ak[j + 1] - ak[j]) / h
    a = ak[j] + da * tau
    v = vk[j] + ak[j] * tau + da * tau**2 / 2
    s = sk[j] + vk[j] * tau + ak[j] * tau**2 / 2 + da * tau**3 / 6
    return s, v, a


def braking_distance(n: int, dt: float, v0: float, a0: float, driver: Driver) -> np.ndarray:
    """Arc length `(n,)` (from 0) of the hardest comfortable stop: jerk-limited ramp to -decel_max."""
    s = np.zeros(n)
    v, a = v0, a0
    for k in range(1, n):
        if v <= 0.0:
            s[k:] = s[k - 1]
            break
        a = max(-driver.decel_max, a - driver.jerk_max * dt)
        v_new = max(0.0, v + a * dt)
        s[k] = s[k - 1] + 0.5 * (v + v_new) * dt
        v = v_new
    return s


def ego_states_along(path: ArcPath, s: np.ndarray, v: np.ndarray, a: np.ndarray, dt: float,
                     wheelbase: float) -> np.ndarray:
    """Ego states `(n, 11)` (rear axle) driving `path` with the profile s, v, a."""
    n = len(s)
    out = np.zeros((n, EGO_STATE_DIM))
    out[:, :3] = path.poses(s)
    k = path.curvature(s)
    out[:, EgoIndex.VELOCITY_X] = v
    out[:, EgoIndex.ACCELERATION_X] = a
    out[:, EgoIndex.ACCELERATION_Y] = v**2 * k
    yaw_rate = v * k
    out[:, EgoIndex.ANGULAR_VELOCITY] = yaw_rate
    out[:, EgoIndex.ANGULAR_ACCELERATION] = np.gradient(yaw_rate, dt)
    steer = np.arctan(wheelbase * k)
    out[:, EgoIndex.STEERING_ANGLE] = steer
    out[:, EgoIndex.STEERING_RATE] = np.gradient(steer, dt)
    return out
