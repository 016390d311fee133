"""A passage wall's solid part as a few convex pieces: the exact wall, whatever its openings.

The wall is the rectangle [y_lo, y_hi] x [0, height] of its plane (x = wall.x, ``thickness``
thick) less its openings, each a rectangle rotated in the plane (a convex quadrilateral; they
may overlap each other or reach past the wall's edges). Boxes aligned with the wall cannot cut a
rotated hole, so the solid part is cut into vertical slabs at every y where the outline bends:
the openings' corners, the crossings of two openings' edges, and where an edge meets the floor
or the top. Inside a slab every opening's lower and upper edge is one straight line and no two
lines cross, so the openings' union is a stack of trapezoids and the solid part between them
is too. A trapezoid is convex: with flat top and bottom it is a box geom, else a prism (a
convex mesh, which MuJoCo collides exactly). Neighbouring slabs' pieces on the same lines are
merged. The physical hole is then the declared opening (a test checks it with MuJoCo's ray
casts); the paper's tilted slot is 6 prisms and 2 boxes (it was 224 strips 5 cm high).

Pure numpy: the scene turns the pieces into geoms.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .corridor import Opening, Wall

__all__ = ["Piece", "opening_polygon", "wall_pieces"]

_EPS = 1e-9  # m: breakpoints closer than this are one
_THIN = 1e-6  # m: a piece thinner than this everywhere is left out (no drone passes a micron)


def opening_polygon(op: Opening) -> np.ndarray:
    """Corners (4, 2) of the opening in the wall plane (y, z), counter-clockwise."""
    c, s = np.cos(np.radians(op.angle_deg)), np.sin(np.radians(op.angle_deg))
    local = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * [op.width / 2, op.height / 2]
    return np.array([[op.y + c * u - s * v, op.z + s * u + c * v] for u, v in local])


@dataclass(frozen=True)
class Piece:
    """A solid trapezoid of the wall plane: y in [y0, y1]; its bottom edge runs from z = b0 (at y0)
    to b1 (at y1), its top edge from t0 to t1 (t >= b)."""

    y0: float
    y1: float
    b0: float
    b1: float
    t0: float
    t1: float

    @property
    def flat(self) -> bool:
        """Top and bottom level: a box."""
        return abs(self.b0 - self.b1) < _EPS and abs(self.t0 - self.t1) < _EPS

    def corners(self) -> np.ndarray:
        """(4, 2) corners (y, z), counter-clockwise; two coincide where the piece is a triangle
        (MuJoCo's convex hull takes the repeated vertex)."""
        return np.array([(self.y0, self.b0), (self.y1, self.b1), (self.y1, self.t1), (self.y0, self.t0)])


def _z_on_edge(p, q, y: float) -> float:
    """z of the edge p -> q (each (y, z)) at ``y``, on the edge's line."""
    return p[1] + (y - p[0]) / (q[0] - p[0]) * (q[1] - p[1])


def _edges(poly: np.ndarray):
    return [(poly[k], poly[(k + 1) % len(poly)]) for k in range(len(poly))]


def _cross_y(p, q, a, b):
    """y of the crossing of segments pq and ab (None if they do not cross at one point)."""
    d1, d2 = q - p, b - a
    den = d1[0] * d2[1] - d1[1] * d2[0]
    if abs(den) < 1e-15:
        return None
    s = ((a[0] - p[0]) * d2[1] - (a[1] - p[1]) * d2[0]) / den
    t = ((a[0] - p[0]) * d1[1] - (a[1] - p[1]) * d1[0]) / den
    return p[0] + s * d1[0] if -1e-12 <= s <= 1 + 1e-12 and -1e-12 <= t <= 1 + 1e-12 else None


def _breakpoints(polys, y_lo: float, y_hi: float, height: float) -> list[float]:
    ys = [y_lo, y_hi]
    for k, poly in enumerate(polys):
        ys.extend(poly[:, 0])
        for p, q in _edges(poly):
            for z in (0.0, height):  # where an edge meets the floor or the top
                if (p[1] - z) * (q[1] - z) < 0:
                    ys.append(p[0] + (z - p[1]) / (q[1] - p[1]) * (q[0] - p[0]))
            for other in polys[k + 1 :]:
                for a, b in _edges(other):
                    y = _cross_y(p, q, a, b)
                    if y is not None:
                        ys.append(y)
    out: list[float] = []
    for y in sorted(min(max(y, y_lo), y_hi) for y in ys):
        if not out or y - out[-1] > _EPS:
            out.append(y)
    return out


def _span(poly: np.ndarray, y0: float, y1: float):
    """The opening's lower and upper edge over the slab [y0, y1] as (z at y0, z at y1) pairs, or
    None where the opening does not span the slab (no corner lies strictly inside it)."""
    ym = (y0 + y1) / 2
    at = []
    for p, q in _edges(poly):
        lo, hi = min(p[0], q[0]), max(p[0], q[0])
        if lo < ym < hi:
            at.append(tuple(_z_on_edge(p, q, y) for y in (ym, y0, y1)))
    if len(at) != 2:  # a convex quadrilateral spans a slab with two edges or none
        return None
    lo, hi = sorted(at)
    return (lo[1], lo[2]), (hi[1], hi[2])


def wall_pieces(wall: Wall, y_lo: float, y_hi: float, height: float) -> list[Piece]:
    """The solid part of ``wall`` between y_lo and y_hi, floor to ``height``, as convex pieces."""
    polys = [opening_polygon(op) for op in wall.openings]
    ys = _breakpoints(polys, y_lo, y_hi, height)
    pieces: list[Piece] = []
    for y0, y1 in zip(ys, ys[1:]):
        holes = []
        for poly in polys:
            span = _span(poly, y0, y1)
            if span is not None:  # clipped to the wall (a hole past the top is then empty)
                (l0, l1), (h0, h1) = [tuple(min(max(z, 0.0), height) for z in e) for e in span]
                holes.append((l0, l1, h0, h1))
        holes.sort(key=lambda h: h[0] + h[1])
        b0 = b1 = 0.0  # the solid part below each hole (or the merged holes), then above the last
        for l0, l1, h0, h1 in holes:
            if l0 + l1 > b0 + b1:
                _keep(pieces, Piece(y0, y1, b0, b1, l0, l1))
            if h0 + h1 > b0 + b1:
                b0, b1 = h0, h1
        _keep(pieces, Piece(y0, y1, b0, b1, height, height))
    return _merged(pieces)


def _keep(pieces: list, p: Piece) -> None:
    if max(p.t0 - p.b0, p.t1 - p.b1) > _THIN:
        pieces.append(p)


def _merged(pieces: list[Piece]) -> list[Piece]:
    """Join a piece to one in the next slab that continues both its edges (same lines)."""

    def slope(z0, z1, p):
        return (z1 - z0) / (p.y1 - p.y0)

    out: list[Piece] = []
    for p in pieces:
        for k, q in enumerate(out):
            if (
                abs(q.y1 - p.y0) <= _EPS
                and abs(q.b1 - p.b0) <= _EPS
                and abs(q.t1 - p.t0) <= _EPS
                and abs(slope(q.b0, q.b1, q) - slope(p.b0, p.b1, p)) < 1e-9
                and abs(slope(q.t0, q.t1, q) - slope(p.t0, p.t1, p)) < 1e-9
            ):
                out[k] = Piece(q.y0, p.y1, q.b0, p.b1, q.t0, p.t1)
                break
        else:
            out.append(p)
    return out
