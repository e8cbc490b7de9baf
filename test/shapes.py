"""Degenerate test geometry: clouds whose pose is not fully observable."""

import numpy as np


def plane(rng, n=20000, half=5.0):
    return np.c_[rng.uniform(-half, half, (n, 2)), rng.normal(0, 0.005, n)]


def line(rng, n=3000, half=5.0):
    return np.c_[rng.uniform(-half, half, n), rng.normal(0, 0.001, (n, 2))]


def corridor(rng, n=30000, half=10.0):
    """Floor and two parallel walls along x: translation along x is unobservable."""
    k = n // 3
    x = rng.uniform(-half, half, 3 * k)
    floor = np.c_[x[:k], rng.uniform(-1, 1, k), np.zeros(k)]
    walls = [np.c_[x[i:i + k], np.full(k, s), rng.uniform(0, 2.5, k)]
             for i, s in ((k, -1.0), (2 * k, 1.0))]
    return np.r_[floor, *walls] + rng.normal(0, 0.003, (3 * k, 3))


DEGENERATE = {'plane': plane, 'line': line, 'corridor': corridor}
