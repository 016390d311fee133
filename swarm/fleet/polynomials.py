"""Piecewise 7th-order polynomials: fitting a sampled reference, evaluating, checking.

Pure numerics (numpy, scipy). A :class:`Trajectory` is what one row-per-piece CSV of
Crazyswarm2's ``uav_trajectory`` format holds: piece durations (P,) and coefficients
(P, 4, 8) for x, y, z, yaw, constant term first, each piece in its own time from 0.

**Fit.** :func:`fit_reference` joins knots placed on the reference's samples with
``scipy.interpolate.BPoly.from_derivatives``: each piece is the quintic that matches the
reference's position, velocity and acceleration at both of its knots (coefficients x^6, x^7 are
zero), so the pieces join continuously in p, p' and p'' by construction. The acceleration at the
samples comes from ``numpy.gradient`` of the sampled velocity (second order in the sample step;
the log holds p and p' only). The knots are refined where the fit misses: uniform pieces,
each piece that misses the tolerances split at its middle sample, until every sample is within
the tolerances (or the count passes a search cap, which reports how many it would need).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.interpolate import BPoly, PPoly

__all__ = ["Trajectory", "FitTolerance", "fit_reference", "MAX_PIECES", "DEGREE"]

DEGREE = 7  # the format's polynomial degree (8 coefficients per axis)
MAX_PIECES = 31  # the Crazyflie firmware's 4 KB trajectory memory holds 31 pieces of 4 x 8 floats
SEARCH_PIECES = 2000  # the refinement gives up here and reports that many as needed


@dataclass(frozen=True)
class FitTolerance:
    """How close the fit must stay to the reference at every sample (half the export's bounds by
    default: the fit is checked on the samples, so the room between samples is kept)."""

    position: float = 0.005  # m
    velocity: float = 0.025  # m/s


@dataclass(frozen=True)
class Trajectory:
    """One drone's piecewise polynomial: ``durations`` (P,) s, ``coeffs`` (P, 4, 8) for x, y, z
    (m) and yaw (rad), constant term first, in each piece's own time tau in [0, duration]."""

    durations: np.ndarray
    coeffs: np.ndarray

    @property
    def pieces(self) -> int:
        return int(len(self.durations))

    @property
    def duration(self) -> float:
        """s, the whole trajectory."""
        return float(np.sum(self.durations))

    @property
    def breaks(self) -> np.ndarray:
        """(P + 1,) s: the pieces' start times and the end, from 0."""
        return np.concatenate([[0.0], np.cumsum(self.durations)])

    def ppoly(self) -> PPoly:
        """The trajectory as ``scipy.interpolate.PPoly`` over (x, y, z, yaw): c (8, P, 4), highest power first."""
        return PPoly(np.ascontiguousarray(self.coeffs[:, :, ::-1].transpose(2, 0, 1)), self.breaks, extrapolate=False)

    def evaluate(self, t: np.ndarray, orders: int = 3) -> np.ndarray:
        """(orders + 1, T, 4): derivatives 0..orders of (x, y, z, yaw) at times ``t`` (T,) s from 0,
        held at the ends outside [0, duration] (at rest: the derivatives are 0 there)."""
        t = np.asarray(t, dtype=float)
        pp = self.ppoly()
        tc = np.clip(t, 0.0, self.duration)
        out = np.empty((orders + 1, t.size, 4))
        for k in range(orders + 1):
            out[k] = (pp if k == 0 else pp.derivative(k))(tc)
            if k:
                out[k][(t < 0.0) | (t > self.duration)] = 0.0
        return out

    def joints(self, orders: int = 2) -> np.ndarray:
        """(P - 1, orders + 1, 4): the jump of derivatives 0..orders at each joint (start of piece
        k+1 minus end of piece k)."""
        out = np.zeros((max(self.pieces - 1, 0), orders + 1, 4))
        for k in range(self.pieces - 1):
            for d in range(orders + 1):
                end = _derivative_at(self.coeffs[k], d, self.durations[k])
                start = _derivative_at(self.coeffs[k + 1], d, 0.0)
                out[k, d] = start - end
        return out


def _derivative_at(c: np.ndarray, d: int, tau: float) -> np.ndarray:
    """(4,): derivative ``d`` of the piece with coefficients c (4, 8) at its time tau."""
    k = np.arange(c.shape[1])
    fall = np.array([np.prod(np.arange(i - d + 1, i + 1)) if i >= d else 0.0 for i in k])
    powers = np.where(k >= d, float(tau) ** np.maximum(k - d, 0), 0.0)
    return c @ (fall * powers)


def _pieces(t: np.ndarray, knots: np.ndarray, p: np.ndarray, v: np.ndarray, a: np.ndarray) -> Trajectory:
    """The quintic Hermite pieces between samples ``knots`` (K,) (indices into t); yaw 0."""
    tk = t[knots]
    y = np.stack([p[knots], v[knots], a[knots]], axis=1)  # (K, 3 derivatives, 3 axes)
    pp = PPoly.from_bernstein_basis(BPoly.from_derivatives(tk, y))
    c = pp.c[::-1]  # (6, P, 3), constant first
    coeffs = np.zeros((len(tk) - 1, 4, DEGREE + 1))
    coeffs[:, :3, : c.shape[0]] = c.transpose(1, 2, 0)
    return Trajectory(durations=np.diff(tk), coeffs=coeffs)


def _misses(
    traj: Trajectory,
    t: np.ndarray,
    knots: np.ndarray,
    p: np.ndarray,
    v: np.ndarray,
    tol: FitTolerance,
    caps: tuple[float, float] | None,
) -> np.ndarray:
    """(P,) bool: the pieces whose samples miss the tolerances (or, with ``caps`` (speed m/s,
    acceleration m/s^2), whose polynomial leaves them at the samples or between them)."""
    tt = t - t[knots[0]]
    ev = traj.evaluate(tt, 2)
    bad_sample = (np.linalg.norm(ev[0, :, :3] - p, axis=1) > tol.position) | (
        np.linalg.norm(ev[1, :, :3] - v, axis=1) > tol.velocity
    )
    piece = np.clip(np.searchsorted(traj.breaks, tt, side="right") - 1, 0, traj.pieces - 1)
    bad = np.zeros(traj.pieces, dtype=bool)
    bad[piece[bad_sample]] = True
    if caps is not None:
        mid = (tt[:-1] + tt[1:]) / 2
        ev_mid = traj.evaluate(np.concatenate([tt, mid]), 2)
        fast = (np.linalg.norm(ev_mid[1, :, :3], axis=1) > caps[0]) | (
            np.linalg.norm(ev_mid[2, :, :3], axis=1) > caps[1]
        )
        where = np.clip(np.searchsorted(traj.breaks, np.concatenate([tt, mid]), side="right") - 1, 0, traj.pieces - 1)
        bad[where[fast]] = True
    return bad


def fit_reference(
    t: np.ndarray,
    p: np.ndarray,
    v: np.ndarray,
    tol: FitTolerance = FitTolerance(),
    caps: tuple[float, float] | None = None,
    min_pieces: int = 2,
    max_pieces: int = MAX_PIECES,
) -> tuple[Trajectory | None, int]:
    """Fit one drone's sampled reference: ``t`` (T,) s, ``p``, ``v`` (T, 3) m, m/s.

    Returns the trajectory (time 0 at t[0]) with the fewest pieces the refinement found, at least
    ``min_pieces``, and that count; ``(None, count)`` when even ``max_pieces`` miss, ``count``
    being how many the refinement needed (at most ``SEARCH_PIECES``)."""
    t, p, v = np.asarray(t, dtype=float), np.asarray(p, dtype=float), np.asarray(v, dtype=float)
    a = np.gradient(v, t, axis=0)
    best = None
    for k in range(min_pieces, max_pieces + 1):  # uniform pieces first: the fewest for a smooth reference
        knots = np.unique(np.round(np.linspace(0, len(t) - 1, k + 1)).astype(int))
        traj = _pieces(t, knots, p, v, a)
        if not _misses(traj, t, knots, p, v, tol, caps).any():
            return traj, traj.pieces
    knots = np.unique(np.round(np.linspace(0, len(t) - 1, min_pieces + 1)).astype(int))
    while True:  # then split where it misses
        traj = _pieces(t, knots, p, v, a)
        bad = _misses(traj, t, knots, p, v, tol, caps)
        if not bad.any():
            best = traj
            break
        splits = [(knots[i] + knots[i + 1]) // 2 for i in np.flatnonzero(bad) if knots[i + 1] - knots[i] > 1]
        if not splits or len(knots) - 1 >= SEARCH_PIECES:
            return None, max(len(knots) - 1 + len(splits), max_pieces + 1)
        knots = np.unique(np.concatenate([knots, splits]))
    return (best, best.pieces) if best.pieces <= max_pieces else (None, best.pieces)
