"""Geometry of the design: the scaled nominal, the shrunk openings, the LP of the best point, segment gaps."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
from scipy.optimize import linprog

from ..formation import FollowerMatrix
from .records import DesignError, DroneLimits


@dataclass(frozen=True)
class _Frame:
    """World-scaled nominal R (n, 3) = L r, the nominal's d0, and the unit conversions."""

    R: np.ndarray
    b0: np.ndarray  # (3,) paper units, the start translation
    d0: np.ndarray  # (3,) m, d of the nominal shape
    x0: float  # m, X at the start (L b0_x)
    L: float
    pairs: np.ndarray  # (P, 2)
    E: np.ndarray  # (P, 3) R_i - R_j


class _RawOpening(Protocol):
    """An opening as the corridor gives it (the fields of ``swarm.world.corridor.Opening``)."""

    @property
    def name(self) -> str: ...
    @property
    def y(self) -> float: ...  # m
    @property
    def z(self) -> float: ...  # m
    @property
    def width(self) -> float: ...  # m
    @property
    def height(self) -> float: ...  # m
    @property
    def angle_deg(self) -> float: ...


@dataclass(frozen=True)
class _Opening:
    wall: int  # index in the corridor's wall list
    index: int  # index in the wall's opening list
    name: str
    y: float
    z: float
    half_w: float  # m, shrunk half-width (radius + margin + tolerance taken off)
    half_h: float
    cos: float
    sin: float
    raw: _RawOpening  # the opening as given


def _shrunk_openings(wall, wi: int, limits: DroneLimits, margin: float) -> list[_Opening]:
    out = []
    for oi, op in enumerate(wall.openings):
        s = limits.radius + margin
        a = np.radians(op.angle_deg)
        out.append(
            _Opening(
                wi, oi, op.name, op.y, op.z, op.width / 2 - s, op.height / 2 - s, float(np.cos(a)), float(np.sin(a)), op
            )
        )
    return out


def _opening_rows(fr: _Frame, op: _Opening, t: float) -> tuple[np.ndarray, np.ndarray]:
    """Rows (4n, 12), bounds (4n,) of 'every agent inside ``op`` shrunk by t more', on z = (vec M, d)."""
    n = fr.R.shape[0]
    Y, Z = np.zeros((n, 12)), np.zeros((n, 12))
    Y[:, 3:6], Y[:, 10] = fr.R, 1.0
    Z[:, 6:9], Z[:, 11] = fr.R, 1.0
    U, V = op.cos * Y + op.sin * Z, -op.sin * Y + op.cos * Z
    u0, v0 = op.cos * op.y + op.sin * op.z, -op.sin * op.y + op.cos * op.z
    hw, hh = op.half_w - t, op.half_h - t
    rows = np.vstack([U, -U, V, -V])
    bounds = np.concatenate([np.full(n, hw + u0), np.full(n, hw - u0), np.full(n, hh + v0), np.full(n, hh - v0)])
    return rows, bounds


def _best_point(ops: list[_Opening]) -> tuple[float, np.ndarray]:
    """LP: the largest t and a point (y, z) inside every opening shrunk by t."""
    A, b = [], []
    for op in ops:
        u0, v0 = op.cos * op.y + op.sin * op.z, -op.sin * op.y + op.cos * op.z
        for row, c0, half in (((op.cos, op.sin), u0, op.half_w), ((-op.sin, op.cos), v0, op.half_h)):
            A += [[row[0], row[1], 1.0], [-row[0], -row[1], 1.0]]
            b += [half + c0, half - c0]
    res = linprog([0, 0, -1], A_ub=A, b_ub=b, bounds=[(None, None)] * 3, method="highs")
    if res.status != 0:
        return -np.inf, np.zeros(2)
    return float(res.x[2]), res.x[:2]


def _segment_gap(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distance of each segment [a_p, b_p] (P, 3) to the origin and the unit direction to its nearest point."""
    ab = b - a
    s = np.clip(-np.einsum("pk,pk->p", a, ab) / np.maximum(np.einsum("pk,pk->p", ab, ab), 1e-300), 0.0, 1.0)
    p = a + s[:, None] * ab
    dist = np.linalg.norm(p, axis=1)
    return dist, p / np.maximum(dist, 1e-300)[:, None]


def _frame(fm: FollowerMatrix, b0: np.ndarray, L: float, altitude: float) -> _Frame:
    R = L * np.asarray(fm.nominal, dtype=float)
    i, j = np.triu_indices(R.shape[0], 1)
    return _Frame(
        R=R,
        b0=b0,
        d0=np.array([0.0, L * b0[1], L * b0[2] + altitude]),
        x0=L * b0[0],
        L=L,
        pairs=np.column_stack([i, j]),
        E=R[i] - R[j],
    )


def _nominal_is_apart(fr: _Frame, delta: float, L: float) -> None:
    dist = np.linalg.norm(fr.E, axis=1)
    p = int(np.argmin(dist))
    if dist[p] < delta:
        i, j = fr.pairs[p]
        raise DesignError(
            "formation.nominal",
            f"agents {i} and {j} are {dist[p]:.2f} m apart in the nominal shape "
            f"(length_scale {L:g}), closer than the drones' collision diameter "
            f"plus the margin ({delta:.2f} m): spread the nominal formation",
        )
