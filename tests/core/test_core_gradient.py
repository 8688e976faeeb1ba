"""align2act.core.gradient: np.gradient's arithmetic for compiled callers."""

from __future__ import annotations

import numpy as np

from align2act.core.gradient import gradient_at, gradient_into, uniform_spacing


def test_gradient_at_equals_numpys_gradient():
    """gradient_at (with uniform_spacing's decision) equals np.gradient(y, x) to the bit at every
    sample: uniform and non-uniform spacings (PathObstacles' coarse grid ends in a shorter step), two samples,
    compiled and as plain Python, also on a strided row (the scorer's stopped-agent test reads an agent's
    centre track)."""
    rng = np.random.default_rng(5)
    grids = [0.1 * np.arange(0, 81, 5), 0.1 * np.unique(np.concatenate([np.arange(0, 80, 15), [80]])),
             np.array([0.0, 1.0]), np.cumsum(rng.random(9))]
    for x in grids:
        y = rng.normal(0, 30, (4, x.size))
        want = np.gradient(y, x, axis=1)
        uniform = bool((np.diff(x) == x[1] - x[0]).all())
        assert uniform_spacing(x) == uniform_spacing.py_func(x) == uniform
        for fn in (gradient_at, gradient_at.py_func):
            assert np.array_equal([[fn(row, x, j, uniform) for j in range(x.size)] for row in y], want)
        track = np.stack([y, y[::-1]], axis=-1)                     # (4, C, 2): row 0's x column is y[0]
        assert all(gradient_at(track[0, :, 0], x, j, uniform) == want[0, j] for j in range(x.size))
    assert not uniform_spacing(grids[1]) and uniform_spacing(grids[0])


def test_gradient_into_is_np_gradient():
    """gradient_into (a whole row) equals np.gradient(y, x) to the bit on the MPC's plan grid, a non-uniform
    grid and two samples, compiled and as plain Python."""
    rng = np.random.default_rng(6)
    for x in (0.5 * np.arange(17), np.cumsum(rng.uniform(0.1, 1.0, 12)), np.array([0.0, 0.5])):
        y = rng.normal(0, 3, x.size)
        for fn in (gradient_into, gradient_into.py_func):
            out = np.empty_like(y)
            fn(y, x, out)
            assert np.array_equal(out, np.gradient(y, x))
