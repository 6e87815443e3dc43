"""Ray sets with exact float64 answers (sweeps 1, 2, 3, 6). Every generator is seeded and returns
plain float64 numpy arrays; casting to float32 is the tested renderer's business (the sweep
records the exact answer of the rounded input where that matters)."""
from __future__ import annotations

import numpy as np


def _unit(v):
    v = np.asarray(v, np.float64)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def random_directions(n: int, rng) -> np.ndarray:
    return _unit(rng.normal(size=(n, 3)))


def icosphere(subdiv: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """Unit icosphere: (positions (V, 3), indices (T, 3)), outward-wound, closed and manifold."""
    t = (1 + 5 ** 0.5) / 2
    v = [(-1, t, 0), (1, t, 0), (-1, -t, 0), (1, -t, 0), (0, -1, t), (0, 1, t), (0, -1, -t),
         (0, 1, -t), (t, 0, -1), (t, 0, 1), (-t, 0, -1), (-t, 0, 1)]
    f = [(0, 11, 5), (0, 5, 1), (0, 1, 7), (0, 7, 10), (0, 10, 11), (1, 5, 9), (5, 11, 4),
         (11, 10, 2), (10, 7, 6), (7, 1, 8), (3, 9, 4), (3, 4, 2), (3, 2, 6), (3, 6, 8), (3, 8, 9),
         (4, 9, 5), (2, 4, 11), (6, 2, 10), (8, 6, 7), (9, 8, 1)]
    verts = [np.asarray(x, np.float64) / np.linalg.norm(x) for x in v]
    for _ in range(subdiv):
        cache: dict = {}

        def mid(a, b):
            key = (min(a, b), max(a, b))
            if key not in cache:
                m = verts[a] + verts[b]
                verts.append(m / np.linalg.norm(m))
                cache[key] = len(verts) - 1
            return cache[key]

        nf = []
        for a, b, c in f:
            ab, bc, ca = mid(a, b), mid(b, c), mid(c, a)
            nf += [(a, ab, ca), (b, bc, ab), (c, ca, bc), (ab, bc, ca)]
        f = nf
    return np.array(verts), np.array(f, np.int64)


def perturbed_sphere(subdiv: int = 2, amp: float = 0.25, seed: int = 0):
    """A closed icosphere whose vertex radii are 1 + amp * U[0, 1): star-shaped about the origin
    (checked: every triangle faces away from it), so every ray from the origin crosses the surface
    exactly once."""
    pos, idx = icosphere(subdiv)
    rng = np.random.default_rng(seed)
    pos = pos * (1.0 + amp * rng.random(len(pos)))[:, None]
    a, b, c = pos[idx[:, 0]], pos[idx[:, 1]], pos[idx[:, 2]]
    n = np.cross(b - a, c - a)
    if np.any(np.einsum("ij,ij->i", n, a) <= 0):
        raise ValueError("perturbation too large: the mesh is no longer star-shaped")
    return pos, idx


def edges(indices) -> np.ndarray:
    e = np.concatenate([indices[:, [0, 1]], indices[:, [1, 2]], indices[:, [2, 0]]])
    return np.unique(np.sort(e, axis=1), axis=0)


def leak_rays(positions, indices, n_random: int, seed: int = 0):
    """Rays from the origin (inside the star-shaped mesh) toward random directions, every edge
    midpoint and every vertex. Returns (directions (R, 3) float64 unit, kind (R,) str array:
    'random' | 'edge' | 'vertex'). The exact answer is one hit per ray."""
    rng = np.random.default_rng(seed)
    e = edges(indices)
    mids = 0.5 * (positions[e[:, 0]] + positions[e[:, 1]])
    d = np.concatenate([random_directions(n_random, rng), _unit(mids), _unit(positions)])
    kind = np.array(["random"] * n_random + ["edge"] * len(mids) + ["vertex"] * len(positions))
    return d, kind


def small_triangles(size: float, aspect: float, n: int, seed: int = 0):
    """Triangles at unit distance from the origin, longest edge ``size``, height ``size/aspect``,
    each facing the origin within 60 degrees, with rays from the origin through each centroid.
    Fewer than ``n`` triangles when big ones would overlap (directions on a Fibonacci sphere).
    Returns (positions (3m, 3), indices (m, 3), directions (m, 3)); ray i should hit triangle i."""
    m = int(np.clip(np.floor(4 * np.pi / (2.5 * size) ** 2), 4, n))
    rng = np.random.default_rng(seed)
    k = np.arange(m) + 0.5
    phi = np.arccos(1 - 2 * k / m)
    th = np.pi * (1 + 5 ** 0.5) * k
    c = np.stack([np.cos(th) * np.sin(phi), np.sin(th) * np.sin(phi), np.cos(phi)], 1)
    # a random tangent frame tilted up to 60 degrees away from facing the origin
    tilt = np.radians(60) * np.sqrt(rng.random(m))
    a1 = _unit(np.cross(c, rng.normal(size=(m, 3))))
    a2 = np.cross(c, a1)
    nrm = np.cos(tilt)[:, None] * c + np.sin(tilt)[:, None] * a1
    e1 = _unit(np.cross(nrm, a2))
    e2 = np.cross(nrm, e1)
    rot = rng.random(m) * 2 * np.pi
    ex = np.cos(rot)[:, None] * e1 + np.sin(rot)[:, None] * e2
    ey = -np.sin(rot)[:, None] * e1 + np.cos(rot)[:, None] * e2
    h = size / aspect
    p0 = -0.5 * size * ex - h / 3 * ey
    p1 = 0.5 * size * ex - h / 3 * ey
    p2 = (2 * h / 3) * ey + 0.1 * size * ex
    p2 = p2 - 0.1 * size * ex / 3           # keep the centroid at c
    tri = np.stack([p0, p1, p2], 1) + c[:, None, :]
    cen = tri.mean(1)
    return tri.reshape(-1, 3), np.arange(3 * m).reshape(m, 3), _unit(cen)


def random_rotation(rng) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


def grazing_rays(angle: float, n: int, seed: int = 0, offset=(0.37, -0.21, 0.55)):
    """A quad [-1, 1]^2 (two triangles), built in the plane z = 0 and then rotated by a random
    rotation and moved by ``offset`` (so no coordinate is exactly zero and float32 rounding moves
    the plane), and rays at ``angle`` radians to it. Half aim at points with |x|, |y| < 0.6 from distance 1 (exact t = 1 by construction); half aim at points
    beyond an edge (1.2 < |x| < 1.6) from distance 3, so they pass over the quad and must miss.
    Returns (positions, indices, origins (n, 3), directions (n, 3), should_hit (n,) bool)."""
    rng = np.random.default_rng(seed)
    pos = np.array([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]], np.float64)
    idx = np.array([[0, 1, 2], [0, 2, 3]])
    h = n // 2
    tgt_hit = np.column_stack([rng.uniform(-0.6, 0.6, h), rng.uniform(-0.6, 0.6, h), np.zeros(h)])
    side = rng.choice([-1.0, 1.0], n - h)
    tgt_miss = np.column_stack([side * rng.uniform(1.2, 1.6, n - h), rng.uniform(-0.6, 0.6, n - h),
                                np.zeros(n - h)])
    az = rng.uniform(0, 2 * np.pi, n)
    # miss rays travel outward over the edge they aim past (x direction = side)
    az[h:] = np.where(side > 0, 0.0, np.pi) + rng.uniform(-0.3, 0.3, n - h)
    d = np.column_stack([np.cos(angle) * np.cos(az), np.cos(angle) * np.sin(az),
                         -np.sin(angle) * np.ones(n)])
    dist = np.concatenate([np.ones(h), 3.0 * np.ones(n - h)])
    tgt = np.concatenate([tgt_hit, tgt_miss])
    o = tgt - dist[:, None] * d
    R = random_rotation(np.random.default_rng(seed + 1000))
    off = np.asarray(offset, np.float64)
    return (pos @ R.T + off, idx, o @ R.T + off, d @ R.T,
            np.concatenate([np.ones(h, bool), np.zeros(n - h, bool)]))


def scattered_triangles(n: int, lo: float, hi: float, seed: int = 0):
    """``n`` triangles whose coordinate magnitude M is log-uniform in [lo, hi): centre M * a random
    unit vector, vertices within 0.05 M of it (small against M: the hard case for offsets), with
    primary rays from 0.2 M away, at up to ~45 degrees from the normal, toward a random interior
    point. Returns (positions, indices, origins, directions, magnitudes)."""
    rng = np.random.default_rng(seed)
    mag = np.exp(rng.uniform(np.log(lo), np.log(hi), n))
    c = random_directions(n, rng) * mag[:, None]
    tri = c[:, None, :] + 0.05 * mag[:, None, None] * random_directions(3 * n, rng).reshape(n, 3, 3)
    nrm = _unit(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]))
    b = rng.dirichlet([2, 2, 2], n)
    tgt = np.einsum("ij,ijk->ik", b, tri)
    side = rng.choice([-1.0, 1.0], n)[:, None] * nrm
    back = _unit(side + rng.uniform(-0.6, 0.6, (n, 3)))
    back = np.where((np.einsum("ij,ij->i", back, side) > 0.5)[:, None], back, side)
    o = tgt + 0.2 * mag[:, None] * back
    return tri.reshape(-1, 3), np.arange(3 * n).reshape(n, 3), o, _unit(tgt - o), mag
