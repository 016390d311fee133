"""The shapes: one opening per wall, the QP of the nearest affine image, the separation SCP."""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from .geometry import _best_point, _Frame, _Opening, _opening_rows, _segment_gap
from .records import DesignError

SCP_ITERATIONS = 12


@dataclass
class _Group:
    walls: list[int]  # indices into the sorted wall list
    openings: list[_Opening]  # one per wall
    t_goal: float = 0.0
    t_best: float = 0.0
    point: np.ndarray | None = None  # (2,) m, the LP's point (y, z), set by _choose_openings
    M: np.ndarray | None = None  # (3, 3), the fitted shape, set by _fit_shapes
    d: np.ndarray | None = None  # (3,) m
    shorten: float = 0.0  # weight of its length along x in the fit (close walls)


def _choose_openings(group: _Group, walls_ops: list[list[_Opening]], cap: float) -> None:
    """One opening per wall of the group: the combination with the largest clearance."""
    best = None
    for combo in itertools.product(*(walls_ops[w] for w in group.walls)):
        t, q = _best_point(list(combo))
        if best is None or t > best[0] + 1e-9:
            best = (t, q, list(combo))
    assert best is not None  # every wall of a group has a usable opening
    group.t_best, group.point, group.openings = best
    goal = min(group.t_best, cap)
    group.t_goal = goal - min(1e-4, goal / 2)  # a little inside the best, for a strictly feasible QP


def _fit_shapes(fr: _Frame, groups: list[_Group], delta: float) -> None:
    """The QP of every group's shape, then the separation SCP; sets group.M, group.d. A group's
    ``shorten`` weight adds its length along x, (max - min of M R_i . e_x)^2 over the nominal's, to
    the objective (for walls too close to reshape between at the nominal length)."""
    import cvxpy as cp  # here, not at the top: importing cvxpy costs about a second

    rows = [_opening_rows(fr, op, g.t_goal) for g in groups for op in g.openings]
    owner = [k for k, g in enumerate(groups) for _ in g.openings]
    extent = max(float(np.ptp(fr.R, axis=0).max()), 1.0)
    cent = np.zeros((2, 12))
    cent[0, 3:6], cent[0, 10] = fr.R.mean(axis=0), 1.0
    cent[1, 6:9], cent[1, 11] = fr.R.mean(axis=0), 1.0
    K = len(groups)
    Z = cp.Variable((K, 12))
    eye = np.eye(3).ravel()
    base = [Z[owner[j]] @ r.T <= b for j, (r, b) in enumerate(rows)] + [Z[:, 9] == 0]
    # the centroid's pull: to the opening's centre (the LP's point for walls that share a shape)
    aim = [np.array([g.openings[0].y, g.openings[0].z]) if len(g.openings) == 1 else g.point for g in groups]
    obj = sum(
        cp.sum_squares(Z[k, :9] - eye) + 1e-4 / extent**2 * cp.sum_squares(cent @ Z[k] - aim[k])
        for k in range(len(groups))
    )
    short = [k for k, g in enumerate(groups) if g.shorten > 0]
    if short:
        ends = cp.Variable((K, 2))  # the shortened groups' least and largest x
        length = max(float(np.ptp(fr.R[:, 0])), 1.0)
        for k in short:
            base += [fr.R @ Z[k, 0:3] >= ends[k, 0], fr.R @ Z[k, 0:3] <= ends[k, 1]]
            obj += groups[k].shorten / length**2 * cp.square(ends[k, 1] - ends[k, 0])

    def solve(sep):
        prob = cp.Problem(cp.Minimize(obj), base + sep)
        prob.solve(solver=cp.CLARABEL)
        if Z.value is None or prob.status not in ("optimal", "optimal_inaccurate"):
            raise DesignError("maneuver.design", f"the shape QP failed ({prob.status})")
        return [Z.value[k, :9].reshape(3, 3) for k in range(K)], [Z.value[k, 9:] for k in range(K)]

    Ms, ds = solve([])
    Ms = _stretched_reference(fr, Ms, delta)
    for _ in range(SCP_ITERATIONS):
        chain = [np.eye(3)] + Ms + [np.eye(3)]
        sep = []
        for k in range(K):  # shape k+1 of the chain sits in blends k (from k) and k+1 (to k+2)
            for j in (k, k + 1):
                _, u = _segment_gap(fr.E @ chain[j].T, fr.E @ chain[j + 1].T)
                G = np.einsum("pr,pc->prc", u, fr.E).reshape(-1, 9)
                sep.append(Z[k, :9] @ G.T >= delta * (1 + 1e-6))
        new, ds = solve(sep)
        cost = [sum(float(np.sum((M - np.eye(3)) ** 2)) for M in shapes) for shapes in (Ms, new)]
        Ms = new
        if cost[0] - cost[1] <= 1e-3 * cost[1] + 1e-9:  # the iterates' objective no longer falls
            break
    for g, M, d in zip(groups, Ms, ds):
        g.M, g.d = M, d


def _directions(count: int = 96, half_angle_deg: float = 90.0) -> np.ndarray:
    """Unit vectors (count + 1, 3) spread over the cap around e_x (a Fibonacci spiral), e_x first."""
    k = np.arange(count)
    cos_t = 1 - (k + 0.5) / count * (1 - np.cos(np.radians(half_angle_deg)))
    phi = k * np.pi * (3 - np.sqrt(5))
    sin_t = np.sqrt(1 - cos_t**2)
    return np.vstack([[1.0, 0.0, 0.0], np.column_stack([cos_t, sin_t * np.cos(phi), sin_t * np.sin(phi)])])


def _stretched_reference(fr: _Frame, Ms: list[np.ndarray], delta: float) -> list[np.ndarray]:
    """The SCP's feasible start: shape by shape along the chain, the QP's shape with its x row
    stretched, M + kappa e_x g^T, by the least change ||M - I|| over directions g near e_x and the
    smallest kappa that keeps every pair ``delta`` apart in the blend from the previous shape, in the
    hold and (for the last shape) in the blend back to the nominal. Only pairs whose blends come
    within ``delta`` in the wall plane (y, z) can be at risk: the stretch moves x alone."""
    cand = _directions()
    ex = np.array([1.0, 0.0, 0.0])
    prev = fr.E  # the previous shape's E_ij (the nominal's first)
    out = []
    for k, M in enumerate(Ms):
        b0 = fr.E @ M.T
        last = k == len(Ms) - 1
        ends = [(prev, b0), (b0, b0)] + ([(b0, fr.E)] if last else [])
        risk = np.min([_segment_gap(a[:, 1:], c[:, 1:])[0] for a, c in ends], axis=0) < delta * (1 + 1e-4)
        if not risk.any():
            out.append(M)
            prev = b0
            continue
        ends = [(a[risk], c[risk]) for a, c in ends]
        gE = fr.E[risk] @ cand.T  # (p, C)

        def feasible(kappa, gE=gE, ends=ends):  # (C,) -> (C,) bool
            shift = kappa[:, None] * gE.T  # (C, p): the stretch of each pair's x
            ok = np.ones(len(cand), dtype=bool)
            for (a, c), moves in zip(ends, [(False, True), (True, True), (True, False)]):
                ax = a[None, :, 0] + (shift if moves[0] else 0.0)
                cx = c[None, :, 0] + (shift if moves[1] else 0.0)
                ayz, cyz = a[None, :, 1:], c[None, :, 1:]
                dx, dyz = cx - ax, cyz - ayz
                t = np.clip(
                    -(ax * dx + np.einsum("pk,pk->p", a[:, 1:], c[:, 1:] - a[:, 1:])[None])
                    / np.maximum(dx**2 + np.einsum("cpk,cpk->cp", dyz, dyz), 1e-300),
                    0,
                    1,
                )
                d2 = (ax + t * dx) ** 2 + np.sum((ayz + t[..., None] * dyz) ** 2, axis=-1)
                ok &= d2.min(axis=1) >= (delta * (1 + 1e-5)) ** 2
            return ok

        hi = np.zeros(len(cand))
        ok = feasible(hi)
        step = delta / max(float(np.abs(gE).max()), 1e-9)
        for _ in range(40):
            if ok.all():
                break
            hi = np.where(ok, hi, step)
            ok = feasible(hi)
            step *= 2.0
        if not ok.any():
            raise DesignError(
                "formation.nominal",
                f"no ordering of the agents along the corridor keeps them {delta:.2f} m apart through the reshapes",
            )
        lo = np.where(hi > 0, hi / 2, 0.0)
        for _ in range(10):
            mid = (lo + hi) / 2
            good = feasible(mid)
            lo, hi = np.where(good, lo, mid), np.where(good, mid, hi)
        stretched = M[None] + hi[:, None, None] * ex[None, :, None] * cand[:, None, :]
        cost = np.where(ok, np.sum((stretched - np.eye(3)) ** 2, axis=(1, 2)), np.inf)
        out.append(stretched[int(np.argmin(cost))])
        prev = fr.E @ out[-1].T
    return out
