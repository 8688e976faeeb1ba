"""mpc.reference's re-timed knots: one compiled pass equal to the numpy expressions it replaced."""

from __future__ import annotations

import numpy as np

from mpc.reference import _retimed_knots


def _numpy_retimed(sf, vnew, tf, tk, kap):
    """The re-timed reference at the knots, as numpy writes it (the reference)."""
    ds = np.diff(sf)
    vs = vnew[1:] + vnew[:-1]
    with np.errstate(divide="ignore", invalid="ignore"):
        dtn = np.where(ds <= 1e-12, 0.0, 2.0 * ds / vs)
    stuck = ~np.isfinite(dtn) | (dtn > 1e6)
    if np.any(stuck):
        cut = int(np.argmax(stuck))
        tnew, s_lim, v_lim = np.concatenate([[0.0], np.cumsum(dtn[:cut])]), sf[:cut + 1], vnew[:cut + 1]
    else:
        tnew, s_lim, v_lim = np.concatenate([[0.0], np.cumsum(dtn)]), sf, vnew
    keep = np.concatenate([[True], np.diff(tnew) > 1e-9])
    tnew, s_lim, v_lim = tnew[keep], s_lim[keep], v_lim[keep]
    sk = np.interp(tk, tnew, s_lim)
    vk = np.interp(tk, tnew, v_lim)
    vk[tk > tnew[-1]] = v_lim[-1] if not np.any(stuck) else 0.0
    sf_inc = np.maximum.accumulate(sf)
    uniq = np.concatenate([[True], np.diff(sf_inc) > 1e-9])
    tau = np.interp(sk, sf_inc[uniq], tf[uniq])
    return vk, tau, np.interp(tau, tf, kap), np.gradient(vk, tk)


def test_retimed_knots_equal_their_numpy_definition():
    """Profiles that run to the end, that stop (a zero speed: the reference ends there), with standing pieces
    (zero-duration, collapsed) and a path that backs up a little (arc length not increasing): the knots' speed,
    time, curvature and acceleration equal numpy's to the bit, compiled and as plain Python."""
    rng = np.random.default_rng(8)
    tf = 0.05 * np.arange(161)
    tk = 0.5 * np.arange(17)
    kinds = set()
    for trial in range(120):
        v = np.abs(rng.normal(8, 4, tf.size))
        if trial % 3 == 1:
            v[rng.integers(20, 150):] = 0.0                    # stops on a path that goes on: the reference ends
        ds = rng.uniform(0.1, 0.6, tf.size)                   # the path's own steps
        if trial % 3 == 2:
            ds[rng.integers(0, 160, 10)] = 0.0                # standing pieces
            ds[rng.integers(0, 160, 3)] = -0.2                # backing up
        sf = np.concatenate([[0.0], np.cumsum(ds[1:])])
        kap = rng.normal(0, 0.05, tf.size)
        want = _numpy_retimed(sf, v, tf, tk, kap)
        kinds.add(bool((want[0][tk > 0] == 0).any()))
        for fn in (_retimed_knots, _retimed_knots.py_func):
            got = [np.empty(tk.size) for _ in range(4)]
            fn(sf, v, tf, tk, kap, *got)
            for g, w in zip(got, want):
                assert np.array_equal(g, w)
    assert kinds == {True, False}
