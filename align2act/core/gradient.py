"""np.gradient's arithmetic for compiled callers: one sample of it, and numpy's uniform-grid decision."""

from __future__ import annotations

from .jit import jit


@jit
def uniform_spacing(x):
    """Whether every spacing of x (C,), C >= 2, equals x[1] - x[0], as np.gradient decides it (gradient_at's
    `uniform`)."""
    for j in range(1, x.size - 1):
        if not (x[j + 1] - x[j]) == (x[1] - x[0]):
            return False
    return True


@jit
def gradient_at(y, x, j, uniform):
    """np.gradient(y, x)[j] of one row y (C,) over x (C,), C >= 2, `uniform` when every spacing of x equals
    x[1] - x[0] (as numpy decides it): numpy's arithmetic, for compiled callers that need one sample."""
    c = x.size
    if j == 0:
        return (y[1] - y[0]) / (x[1] - x[0])
    if j == c - 1:
        return (y[c - 1] - y[c - 2]) / ((x[1] - x[0]) if uniform else (x[c - 1] - x[c - 2]))
    if uniform:
        return (y[j + 1] - y[j - 1]) / (2.0 * (x[1] - x[0]))
    h1, h2 = x[j] - x[j - 1], x[j + 1] - x[j]
    a, b, cc = -h2 / (h1 * (h1 + h2)), (h2 - h1) / (h1 * h2), h1 / (h2 * (h1 + h2))
    return a * y[j - 1] + b * y[j] + cc * y[j + 1]


@jit
def gradient_into(y, x, out):
    """np.gradient(y, x) of one row y (C,) over x (C,), C >= 2, into out (C,): numpy's arithmetic (gradient_at
    at every sample, with uniform_spacing's decision)."""
    uniform = uniform_spacing(x)
    for j in range(y.size):
        out[j] = gradient_at(y, x, j, uniform)
