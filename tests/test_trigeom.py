"""closest_point_triangle against an extended-precision brute-force reference."""
from __future__ import annotations

import numpy as np
import pytest
from numba import njit

from agridem.engine.trigeom import (
    FEATURE_EDGE_AB,
    FEATURE_EDGE_BC,
    FEATURE_EDGE_CA,
    FEATURE_FACE,
    FEATURE_VERTEX_A,
    FEATURE_VERTEX_B,
    FEATURE_VERTEX_C,
    closest_point_triangle,
)

N_CASES = 10_000


@njit
def _batch(p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray):
    """Loop in compiled code, which is how the contact kernels call (and inline) it."""
    n = p.shape[0]
    q = np.empty((n, 3))
    feature = np.empty(n, dtype=np.int64)
    for i in range(n):
        q[i, 0], q[i, 1], q[i, 2], feature[i] = closest_point_triangle(
            p[i, 0], p[i, 1], p[i, 2],
            a[i, 0], a[i, 1], a[i, 2],
            b[i, 0], b[i, 1], b[i, 2],
            c[i, 0], c[i, 1], c[i, 2],
        )
    return q, feature


def _dot(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    return np.einsum("ij,ij->i", u, v)


def _brute_force(p, a, b, c):
    """Exhaustive closest-point candidates per feature, in extended precision.

    Returns ``(cand, dist, inside)``: for each feature code the candidate point
    (face: projection onto the plane; edges: clamped segment projections;
    vertices: the corners) and its distance from ``p``, and whether the face
    projection falls inside the triangle (only then is it admissible).
    """
    p, a, b, c = (np.asarray(x, dtype=np.longdouble) for x in (p, a, b, c))
    cand = np.empty((7,) + p.shape, dtype=np.longdouble)
    n = np.cross(b - a, c - a)
    n /= np.sqrt(_dot(n, n))[:, None]
    q = p - _dot(p - a, n)[:, None] * n
    inside = np.ones(len(p), dtype=bool)
    for u, v in ((a, b), (b, c), (c, a)):
        inside &= _dot(np.cross(v - u, q - u), n) >= 0.0
    cand[FEATURE_FACE] = q
    for code, (u, v) in zip(
        (FEATURE_EDGE_AB, FEATURE_EDGE_BC, FEATURE_EDGE_CA), ((a, b), (b, c), (c, a))
    ):
        e = v - u
        t = np.clip(_dot(p - u, e) / _dot(e, e), 0.0, 1.0)
        cand[code] = u + t[:, None] * e
    cand[FEATURE_VERTEX_A], cand[FEATURE_VERTEX_B], cand[FEATURE_VERTEX_C] = a, b, c
    dist = np.sqrt(np.sum((cand - p) ** 2, axis=2))
    return cand, dist, inside


def _admissible(dist: np.ndarray, inside: np.ndarray) -> np.ndarray:
    """Candidate distances with the face excluded where P projects outside."""
    out = dist.copy()
    out[FEATURE_FACE, ~inside] = np.inf
    return out


def _random_cases(rng: np.random.Generator, thinness: float | None):
    """Random triangles and query points; ``thinness`` makes slivers.

    Slivers put C near the line AB (height ``thinness`` times |AB|), either
    between A and B or well beyond them (an obtuse needle).  A third of the
    points are spread around the triangle, a third near its plane, and a
    third straight above or below an interior point (face region).
    """
    a = rng.normal(size=(N_CASES, 3))
    b = rng.normal(size=(N_CASES, 3))
    if thinness is None:
        c = rng.normal(size=(N_CASES, 3))
    else:
        ab = b - a
        off = np.cross(ab, rng.normal(size=(N_CASES, 3)))
        off *= (thinness * np.linalg.norm(ab, axis=1) / np.linalg.norm(off, axis=1))[:, None]
        t = rng.uniform(-1.0, 2.0, size=N_CASES)[:, None]
        c = a + t * ab + off
    w = rng.dirichlet(np.ones(3), size=N_CASES)
    centre = w[:, :1] * a + w[:, 1:2] * b + w[:, 2:] * c
    normal = np.cross(b - a, c - a)
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    spread = rng.normal(scale=1.5, size=(N_CASES, 3))
    group = rng.integers(0, 3, size=N_CASES)
    in_plane = group > 0
    spread[in_plane] -= _dot(spread[in_plane], normal[in_plane])[:, None] * normal[in_plane]
    spread[group == 2] = 0.0
    spread[in_plane] += rng.normal(scale=0.1, size=(in_plane.sum(), 1)) * normal[in_plane]
    return centre + spread, a, b, c


# Tolerances are relative to the problem's coordinate scale.  For a sliver of
# relative thickness delta the closest point is ill-conditioned: rounding the
# corner coordinates by eps tilts the plane by ~eps/delta, so no float64
# method can beat ~eps/delta; 1e-12 holds down to delta = 1e-3.
@pytest.mark.parametrize(
    ("thinness", "rel"),
    [(None, 1e-12), (1e-2, 1e-12), (1e-3, 1e-12), (1e-4, 1e-11), (1e-6, 1e-9)],
)
def test_matches_brute_force(thinness: float | None, rel: float) -> None:
    rng = np.random.default_rng(12345 if thinness is None else int(-np.log10(thinness)))
    p, a, b, c = _random_cases(rng, thinness)
    q, feature = _batch(p, a, b, c)
    rows = np.arange(N_CASES)
    cand, dist, inside = _brute_force(p, a, b, c)
    best = _admissible(dist, inside).min(axis=0)
    tol = rel * np.max(np.abs(np.stack([p, a, b, c])), axis=(0, 2))

    # Same distance as the exhaustive minimum ...
    d_kernel = np.sqrt(np.sum((q.astype(np.longdouble) - p) ** 2, axis=1))
    assert np.all(np.abs(d_kernel - best) <= tol)
    # ... attained by a point on the triangle, hence the closest point
    # (unique, by convexity), checked without comparing ill-conditioned
    # positions near region borders.
    _, dist_q, inside_q = _brute_force(q, a, b, c)
    assert np.all(_admissible(dist_q, inside_q).min(axis=0) <= tol)
    # ... lying on the reported feature (vertex, edge segment or face plane).
    assert np.all(dist_q[feature, rows] <= tol)
    if thinness is None:
        q_ref = cand[_admissible(dist, inside).argmin(axis=0), rows]
        assert np.all(np.linalg.norm((q - q_ref).astype(np.float64), axis=1) <= tol)
    assert set(np.unique(feature)) == set(range(7))


def test_python_call_and_known_regions() -> None:
    # Unit right triangle in z = 0: A origin, B on x, C on y.
    tri = (0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0)
    cases = {
        (0.25, 0.25, 2.0): ((0.25, 0.25, 0.0), FEATURE_FACE),
        (0.5, -1.0, 0.5): ((0.5, 0.0, 0.0), FEATURE_EDGE_AB),
        (1.0, 1.0, -3.0): ((0.5, 0.5, 0.0), FEATURE_EDGE_BC),
        (-2.0, 0.5, 0.0): ((0.0, 0.5, 0.0), FEATURE_EDGE_CA),
        (-1.0, -1.0, 1.0): ((0.0, 0.0, 0.0), FEATURE_VERTEX_A),
        (2.0, -0.5, 0.0): ((1.0, 0.0, 0.0), FEATURE_VERTEX_B),
        (-0.5, 3.0, 1.0): ((0.0, 1.0, 0.0), FEATURE_VERTEX_C),
    }
    for point, (expected, code) in cases.items():
        qx, qy, qz, feature = closest_point_triangle(*point, *tri)
        assert feature == code
        np.testing.assert_allclose((qx, qy, qz), expected, atol=1e-15)


def test_collinear_distinct_corners_give_edge_or_vertex() -> None:
    # Zero-area triangle with distinct corners: the face branch (which divides
    # by the doubled area) must never be reached.
    tri = (0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 3.0, 0.0, 0.0)
    for x in np.linspace(-1.0, 4.0, 51):
        qx, qy, qz, feature = closest_point_triangle(x, 0.7, -0.2, *tri)
        assert feature != FEATURE_FACE
        np.testing.assert_allclose((qx, qy, qz), (min(max(x, 0.0), 3.0), 0.0, 0.0), atol=1e-15)
