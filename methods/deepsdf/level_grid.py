"""A signed-distance grid for marching cubes, evaluated exactly only near the zero level sets.

Marching cubes reads a grid's values only on edges whose end points differ in sign. For a field
that is L-Lipschitz (a signed distance: L = 1), a coarse cell whose corners all have one sign and
|f| > L * (half the cell's diagonal) has that sign everywhere inside. So: evaluate every
`stride`-th node, evaluate the fine nodes of every coarse cell that is not so certified for some
channel exactly, and fill the rest by trilinear interpolation of the coarse nodes (which keeps
their sign). The signs, and so the meshes and connected components, are those of the dense grid;
the values there are the same up to the evaluator's float rounding. The atlas network is not an
exact distance: `LIPSCHITZ_BOUND` leaves room above its measured slopes (about 1.4 mm/mm on the
default atlas's grids), and `tests/deepsdf/test_level_grid.py` compares with the dense grid.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

LIPSCHITZ_BOUND = 2.0  # assumed bound of |grad f| (mm/mm); the default atlas measures ~1.4
STRIDES = (3, 4, 2)  # coarse strides tried in this order; the first that divides n - 1 is used


def stride_for(n: int) -> int | None:
    """The coarse stride for an n-node axis, or None when none fits (the grid is then dense)."""
    return next((r for r in STRIDES if (n - 1) % r == 0 and (n - 1) // r >= 2), None)


def _upsample(coarse: np.ndarray, r: int, axis: int) -> np.ndarray:
    """Linear interpolation along `axis` from nodes 0, r, 2r, ... to every node."""
    m = coarse.shape[axis] - 1
    i = np.arange(m * r + 1)
    q = np.minimum(i // r, m - 1)
    t = ((i - q * r) / r).astype(coarse.dtype)
    shape = [1] * coarse.ndim
    shape[axis] = -1
    lo = np.take(coarse, q, axis=axis)
    hi = np.take(coarse, q + 1, axis=axis)
    return lo + t.reshape(shape) * (hi - lo)


def level_grid(evaluate: Callable[[np.ndarray], np.ndarray], axes: list[np.ndarray],
               lipschitz: float = LIPSCHITZ_BOUND) -> tuple[np.ndarray, int]:
    """(values (n0, n1, n2, C), exact evaluations) of `evaluate` ((P, 3) mm -> (P, C)) on the grid
    spanned by three evenly spaced `axes`, exact wherever marching cubes can read it (module doc)."""
    n = [len(a) for a in axes]
    strides = {stride_for(k) for k in n}
    r = strides.pop() if len(strides) == 1 else None
    if r is None:  # axes without a common stride: evaluate densely
        pts = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
        vals = np.asarray(evaluate(pts))
        return vals.reshape(*n, -1), len(pts)
    coarse_axes = [a[::r] for a in axes]
    coarse_pts = np.stack(np.meshgrid(*coarse_axes, indexing="ij"), axis=-1).reshape(-1, 3)
    coarse = np.asarray(evaluate(coarse_pts)).reshape(*[len(a) for a in coarse_axes], -1)
    m = [len(a) - 1 for a in coarse_axes]
    corners = np.stack([coarse[i:i + m[0], j:j + m[1], k:k + m[2]] for i in (0, 1) for j in (0, 1) for k in (0, 1)])
    half_diagonal = 0.5 * float(np.linalg.norm([a[r] - a[0] for a in axes]))
    certified = ((np.abs(corners).min(axis=0) > lipschitz * half_diagonal)
                 & (np.sign(corners) == np.sign(corners[0])).all(axis=0)).all(axis=-1)  # (m0, m1, m2)
    # fine nodes of every uncertified coarse cell, its faces included
    fine_cells = ~certified
    for ax in range(3):
        fine_cells = np.repeat(fine_cells, r, axis=ax)
    needed = np.zeros(n, dtype=bool)
    for i in (0, 1):
        for j in (0, 1):
            for k in (0, 1):
                needed[i:i + n[0] - 1, j:j + n[1] - 1, k:k + n[2] - 1] |= fine_cells
    vals = coarse
    for ax in range(3):
        vals = _upsample(vals, r, ax)
    vals = np.ascontiguousarray(vals)
    idx = np.nonzero(needed)
    if len(idx[0]):
        pts = np.stack([axes[0][idx[0]], axes[1][idx[1]], axes[2][idx[2]]], axis=-1)
        vals[idx] = np.asarray(evaluate(pts), dtype=vals.dtype)
    return vals, len(coarse_pts) + len(idx[0])
