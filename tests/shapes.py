"""Small closed, outward-oriented test surfaces shared by the curvature and thickness tests."""

from pathlib import Path

import numpy as np


def concat(*meshes):
    """One ``(vertices, triangles)`` of several meshes (their indices offset)."""
    vs, ts, off = [], [], 0
    for v, t in meshes:
        vs.append(v)
        ts.append(t + off)
        off += len(v)
    return np.concatenate(vs), np.concatenate(ts)


def _merge(v, t, tol=1e-9):
    key = np.round(v / tol).astype(np.int64)
    _, first, inv = np.unique(key, axis=0, return_index=True, return_inverse=True)
    return v[first], inv.reshape(-1)[t]


def icosphere(level, r=1.0):
    p = (1 + 5**0.5) / 2
    v = np.array(
        [[-1, p, 0], [1, p, 0], [-1, -p, 0], [1, -p, 0], [0, -1, p], [0, 1, p],
         [0, -1, -p], [0, 1, -p], [p, 0, -1], [p, 0, 1], [-p, 0, -1], [-p, 0, 1]], float)
    t = np.array(
        [[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4],
         [11, 10, 2], [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8],
         [3, 8, 9], [4, 9, 5], [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1]], np.int64)
    v /= np.linalg.norm(v, axis=1)[:, None]
    for _ in range(level):
        a, b, c = t[:, 0], t[:, 1], t[:, 2]
        nt, n0 = len(t), len(v)
        ab = n0 + np.arange(nt)
        bc, ca = ab + nt, ab + 2 * nt
        v = np.concatenate([v, (v[a] + v[b]) / 2, (v[b] + v[c]) / 2, (v[c] + v[a]) / 2])
        t = np.concatenate([np.stack([a, ab, ca], 1), np.stack([ab, b, bc], 1),
                            np.stack([ca, bc, c], 1), np.stack([ab, bc, ca], 1)])
        v, t = _merge(v, t)
        v /= np.linalg.norm(v, axis=1)[:, None]
    return v * r, t


def torus(R, r, nu, nv):
    u = np.linspace(0, 2 * np.pi, nu, endpoint=False)
    w = np.linspace(0, 2 * np.pi, nv, endpoint=False)
    U, W = np.meshgrid(u, w, indexing="ij")
    v = np.stack([(R + r * np.cos(W)) * np.cos(U), (R + r * np.cos(W)) * np.sin(U),
                  r * np.sin(W)], -1).reshape(-1, 3)
    i, j = np.meshgrid(np.arange(nu), np.arange(nv), indexing="ij")
    a = i * nv + j
    b = ((i + 1) % nu) * nv + j
    c = ((i + 1) % nu) * nv + (j + 1) % nv
    d = i * nv + (j + 1) % nv
    t = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3),
                        np.stack([a, c, d], -1).reshape(-1, 3)])
    return v, t.astype(np.int64)


def box(lo, hi, k=4):
    """Axis-aligned box, every face a k x k grid of quads split into two triangles."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    g = np.linspace(0, 1, k + 1)
    A, B = (x.reshape(-1) for x in np.meshgrid(g, g, indexing="ij"))
    i, j = np.meshgrid(np.arange(k), np.arange(k), indexing="ij")
    q0 = (i * (k + 1) + j).reshape(-1)
    q1, q3 = q0 + (k + 1), q0 + 1
    q2 = q1 + 1
    quads = np.concatenate([np.stack([q0, q1, q2], 1), np.stack([q0, q2, q3], 1)])
    vs, ts, off = [], [], 0
    for ax in range(3):
        for side in (0, 1):
            p = np.zeros((len(A), 3))
            p[:, ax] = side
            p[:, (ax + 1) % 3] = A
            p[:, (ax + 2) % 3] = B
            vs.append(lo + p * (hi - lo))
            ts.append((quads if side else quads[:, ::-1]) + off)
            off += len(p)
    return _merge(np.concatenate(vs), np.concatenate(ts))


def read_raw(path):
    """Parse a `.raw` surface: `npoints ntris`, npoints `x y z` lines, ntris `i j k` lines."""
    tok = Path(path).read_text().split()
    n, m = int(tok[0]), int(tok[1])
    v = np.array(tok[2 : 2 + 3 * n], dtype=np.float64).reshape(n, 3)
    t = np.array(tok[2 + 3 * n : 2 + 3 * n + 3 * m], dtype=np.int64).reshape(m, 3)
    return v, t
