"""Closed surfaces from open patches: a triangle strip between two boundary loops and consistent
outward winding, checked watertight.

The biv-me model's LV epicardium meets the RV epicardium along the RV insertion, not the septum:
its LV epicardium closes only through a strip (`bridge`) from that junction loop to the border of
the septum, and its RV epicardium through the same strip.
"""

from __future__ import annotations

import numpy as np

from shapeuq.datasets import meshcheck


def _closed_loop_length(points: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(np.vstack([points, points[:1]]), axis=0), axis=1).sum())


def bridge(vertices: np.ndarray, loop_a: list[int], loop_b: list[int]) -> np.ndarray:
    """Triangles (F, 3) joining two closed vertex loops with the least total edge length.

    The loops are put in the same rotational sense and the start of `loop_b` nearest to the start of
    `loop_a` is found; then dynamic programming over the two polylines chooses, step by step,
    which loop advances (the classic optimal strip between two contours, Fuchs et al. 1977).
    """
    a, b = list(loop_a), list(loop_b)
    pa, pb = vertices[a], vertices[b]
    # same sense: the reversed b is kept if it runs closer alongside a
    def offset_cost(bb):
        pbb = vertices[bb]
        j = int(np.argmin(np.linalg.norm(pbb - pa[0], axis=1)))
        t = np.linspace(0, 1, 16, endpoint=False)
        ia = (t * len(a)).astype(int)
        ib = (j + t * len(bb)).astype(int) % len(bb)
        return float(np.linalg.norm(pa[ia] - pbb[ib], axis=1).sum()), j
    fwd, rev = offset_cost(b), offset_cost(b[::-1])
    if rev[0] < fwd[0]:
        b = b[::-1]
        j = rev[1]
    else:
        j = fwd[1]
    b = b[j:] + b[:j]
    pb = vertices[b]
    n, m = len(a), len(b)
    # cost[i, k]: least cost of a strip joining a[0..i] and b[0..k] (closing back at a[0], b[0])
    inf = np.inf
    cost = np.full((n + 1, m + 1), inf)
    step = np.zeros((n + 1, m + 1), dtype=np.int8)
    cost[0, 0] = 0.0

    def pa_(i):
        return pa[i % n]

    def pb_(k):
        return pb[k % m]
    for i in range(n + 1):
        for k in range(m + 1):
            if i == 0 and k == 0:
                continue
            best, how = inf, 0
            if i > 0 and cost[i - 1, k] < inf:  # triangle (a[i-1], a[i], b[k])
                c = cost[i - 1, k] + np.linalg.norm(pa_(i) - pb_(k))
                best, how = c, 1
            if k > 0 and cost[i, k - 1] < inf:  # triangle (a[i], b[k], b[k-1])
                c = cost[i, k - 1] + np.linalg.norm(pa_(i) - pb_(k))
                if c < best:
                    best, how = c, 2
            cost[i, k], step[i, k] = best, how
    tris = []
    i, k = n, m
    while i > 0 or k > 0:
        if step[i, k] == 1:
            tris.append((a[(i - 1) % n], a[i % n], b[k % m]))
            i -= 1
        else:
            tris.append((a[i % n], b[k % m], b[(k - 1) % m]))
            k -= 1
    return np.array(tris[::-1], dtype=np.int64)


def orient_outward(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """The faces of a closed, connected surface wound consistently (each edge used once in each
    direction, by a walk over neighbouring faces), with its normals pointing outward (positive
    enclosed volume)."""
    faces = np.array(faces, dtype=np.int64)
    directed = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    owner = np.tile(np.arange(len(faces)), 3)
    key = np.sort(directed, axis=1)
    order = np.lexsort((key[:, 1], key[:, 0]))
    key, owner_sorted, directed_sorted = key[order], owner[order], directed[order]
    same = (key[1:] == key[:-1]).all(axis=1)
    neighbours: list[list[tuple[int, bool]]] = [[] for _ in range(len(faces))]
    for i in np.nonzero(same)[0].tolist():
        f, g = int(owner_sorted[i]), int(owner_sorted[i + 1])
        agree = bool((directed_sorted[i] == directed_sorted[i + 1]).all())  # same direction: one must flip
        neighbours[f].append((g, agree))
        neighbours[g].append((f, agree))
    flip = np.zeros(len(faces), dtype=bool)
    seen = np.zeros(len(faces), dtype=bool)
    for start in range(len(faces)):
        if seen[start]:
            continue
        seen[start] = True
        stack = [start]
        while stack:
            f = stack.pop()
            for g, agree in neighbours[f]:
                if not seen[g]:
                    seen[g] = True
                    flip[g] = flip[f] ^ agree
                    stack.append(g)
    faces[flip] = faces[flip][:, ::-1]
    a, b, c = vertices[faces[:, 0]], vertices[faces[:, 1]], vertices[faces[:, 2]]
    if np.einsum("ij,ij->i", a, np.cross(b, c)).sum() < 0:
        faces = faces[:, ::-1]
    return np.ascontiguousarray(faces)


def closed_surface(vertices: np.ndarray, faces: np.ndarray, name: str) -> tuple[np.ndarray, np.ndarray]:
    """(vertices, faces) of the patches `faces` as one closed, outward surface with only the vertices
    it uses; raises ValueError naming `name` if it is not watertight."""
    used, inverse = np.unique(faces, return_inverse=True)
    v, f = vertices[used], inverse.reshape(-1, 3)
    loops = meshcheck.boundary_loops(f)
    if loops:
        raise ValueError(f"{name} is not closed: {len(loops)} open boundary loop(s) of "
                         f"{', '.join(str(len(lp)) for lp in loops)} vertices")
    f = orient_outward(v, f)
    if not meshcheck.is_watertight(f):
        raise ValueError(f"{name} is not watertight (an edge is shared by other than two faces)")
    return v, f
