"""Loaders of the scenario's top level and of ``[formation]``, ``[dynamics]``, ``[gains]``,
``[rates]`` and ``[success]``: each reads its table through a :class:`.reader.Reader`."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .. import rules
from ..planning.dynamics import Integrator
from ..planning.formation import FollowerMatrix, FormationError, follower_matrix
from ..planning.planner import LAWS, SWITCHINGS, boundary_layer_rule
from .checks import MAX_AGENTS, MAX_DURATION, MAX_GAIN, MAX_LENGTH, Check, between, one_of, positive, up_to, within
from .model import GainSpec, Rates, Success
from .reader import Reader, all_numbers, describe

__all__ = ["header", "formation", "dynamics", "gains", "rates", "success"]

_SEED = Check(rules.SEED.need, rules.SEED.accepts, f"must be {rules.SEED.need}")  # the rule --seed and seed= follow


def header(root: Reader, path: Path, design: bool = False) -> dict:
    """The top-level keys; with ``[maneuver] design`` the design computes ``duration``."""
    if design and root.has("duration"):
        raise root.err("duration", 'computed by the design (maneuver.design = "auto"): leave it out')
    name = root.get(
        "name",
        str,
        path.stem,
        default_text="the file's name without .toml",
        doc="the scenario's name: output folder runs/NAME and the title of reports",
    )
    description = root.get("description", str, "", doc="one line shown by `swarm scenarios`")
    seed = root.get(
        "seed",
        int,
        0,
        check=_SEED,
        doc="seed of every random draw (initial errors, measurement noise, gusts, packet loss)",
    )
    t_start = root.get(
        "t_start", float, 0.0, check=within(-1e6, 1e6, unit="s"), doc="s, paper time at which the run starts"
    )
    duration = (
        0.0
        if design
        else root.get(
            "duration",
            float,
            check=up_to(MAX_DURATION, "s", strict_low=True),
            default_text='required (computed with maneuver.design = "auto")',
            doc="s, length of the run from t_start (at least one planner step, rates.planner_dt)",
        )
    )
    noise = root.get(
        "noise",
        float,
        0.0,
        check=Check(rules.NOISE.need, rules.NOISE.accepts, f"must be {rules.NOISE.need}"),
        doc="m, standard deviation of the drones' position measurement noise",
    )
    return dict(
        name=name, description=description, path=path, seed=seed, t_start=t_start, duration=duration, noise=noise
    )


def _index_map(fr: Reader, tab: dict, key: str, numbers: bool) -> dict[int, list]:
    """``{ 4 = [...], ... }`` keyed by agent index: lists of agent indices, or of weights (``numbers``)."""
    out = {}
    for k, v in tab.items():
        try:
            out[int(k)] = v
        except ValueError:
            raise fr.err(f"{key}.{k}", "keys must be agent indices") from None
        if not isinstance(v, list) or not v:
            raise fr.err(f"{key}.{k}", f"expected a non-empty list, got {describe(v)}")
        if numbers and not all(all_numbers(x) and not isinstance(x, list) for x in v):
            raise fr.err(f"{key}.{k}", f"expected numbers, got {describe(v)}")
        if numbers and not all(np.isfinite(v)):
            raise fr.err(f"{key}.{k}", "non-finite weight")
        if not numbers and any(isinstance(j, bool) or not isinstance(j, int) or j < 0 for j in v):
            raise fr.err(f"{key}.{k}", f"expected agent indices (whole numbers >= 0), got {describe(v)}")
    return out


def formation(fr: Reader) -> tuple[FollowerMatrix, np.ndarray]:
    """``[formation]``: the nominal shape r, the leaders and the follower graph (eq. (pao))."""
    nominal = fr.array(
        "nominal",
        (None, 3),
        doc="paper units, the nominal formation r: one row (x, y, z) per agent",
        check=Check(
            f"at most {MAX_AGENTS} agents, |r| <= {MAX_LENGTH:g}",
            lambda a: len(a) <= MAX_AGENTS and bool(np.abs(a).max(initial=0) <= MAX_LENGTH),
            lambda a: (
                f"{len(a)} agents: at most {MAX_AGENTS}"
                if len(a) > MAX_AGENTS
                else f"entries must be within [-{MAX_LENGTH:g}, {MAX_LENGTH:g}]"
            ),
        ),
    )
    leaders = fr.indices("leaders", doc="the leaders' agent indices; the other agents are followers")
    nb_raw = fr.get(
        "neighbors",
        dict,
        type_text="table { follower index = list of agent indices }",
        doc="each follower's neighbour set N_i (agents whose outputs it receives)",
    )
    w_raw = fr.get(
        "weights",
        dict,
        {},
        type_text="table { follower index = list of numbers }",
        default_text="solved from the nominal",
        doc="the weights w_ij of each follower's neighbours, "
        "in the order of its neighbour set (rows of Omega_f are -w_ij)",
    )
    try:
        fm = follower_matrix(
            nominal,
            _index_map(fr, nb_raw, "neighbors", False),
            leaders,
            weights=_index_map(fr, w_raw, "weights", True) or None,
        )
        fm.require_localizable()
    except FormationError as exc:
        raise fr.err("neighbors", str(exc)) from None
    fr.finish()
    return fm, nominal


def dynamics(dy: Reader) -> tuple[Integrator, str, float]:
    """``[dynamics]``: the agents' order m and output matrix C, the law and the initial error."""
    m = dy.get("order", int, check=between(1, 8), doc="order m of the agents' integrator chain, p^(m) = u")
    c = dy.array(
        "C",
        (None, 3 * m),
        None,
        dims=("p", "3 order"),
        default_text="positions (C = [I 0 ... 0])",
        check=Check(
            "at most 3 order rows",
            lambda a: len(a) <= 3 * m,
            lambda a: f"{len(a)} rows: at most 3 order = {3 * m} (y = C x cannot hold more)",
        ),
        doc="output matrix C of y = C x (x stacks p and its m - 1 derivatives)",
    )
    agent = Integrator.positions(m) if c is None else Integrator(m=m, C=c)
    law = dy.get("law", str, "follower1", check=one_of(LAWS, "law"), doc="the followers' control law")
    initial_error = dy.get(
        "initial_error",
        float,
        0.0,
        check=up_to(MAX_LENGTH, "m"),
        doc="m, random offset of the planner agents' initial positions",
    )
    dy.finish()
    return agent, law, initial_error


def gains(gn: Reader, m: int) -> GainSpec:
    """``[gains]``: the observer poles, decay rate, c1, c2, zeta and the switching of c2 sgn(v)."""

    def _auto(key: str, kind: type, doc: str):
        is_poles = kind is tuple
        v = gn.raw(
            key,
            "auto",
            type_text='"auto" or ' + ("array of order numbers" if is_poles else "number"),
            range_text=f"[-{MAX_GAIN:g}, 0) each" if is_poles else f"(0, {MAX_GAIN:g}]",
            doc=doc,
        )
        if v == "auto":
            return None
        if kind is float and isinstance(v, (int, float)) and not isinstance(v, bool) and v > 0:
            if not np.isfinite(v):
                raise gn.err(key, f"must be a finite number, got {v!r}")
            if v > MAX_GAIN:
                raise gn.err(key, f"must be at most {MAX_GAIN:g} (the bound of what is physical here)")
            return float(v)
        if is_poles and isinstance(v, list):
            arr = gn.parse_array(key, (m,), Check("< 0 each", lambda a: bool(np.all(a < 0)), "poles must be negative"))
            gn.require(
                key,
                arr,
                Check(
                    "",
                    lambda a: bool(np.all(a >= -MAX_GAIN)),
                    f"each pole must be >= -{MAX_GAIN:g} (the bound of what is physical here)",
                ),
                record=False,
            )
            return tuple(arr.tolist())
        raise gn.err(key, f'expected "auto" or a positive number, got {v!r}')

    phi = gn.get(
        "boundary_layer", float, 0.0, check=up_to(MAX_GAIN), doc='width phi of sat(v / phi) with switching = "boundary"'
    )
    # boundary_layer alone still means switching = "boundary"
    switching = gn.get(
        "switching",
        str,
        "boundary" if phi > 0 else "implicit",
        check=one_of(SWITCHINGS, "switching"),
        default_text='"implicit" ("boundary" when boundary_layer > 0)',
        doc="discretisation of c2 sgn(v): backward Euler, sgn at each RK4 stage, or a boundary layer",
    )
    why = boundary_layer_rule(switching, phi)  # the planner's own rule
    gn.require(
        "boundary_layer", phi, Check('> 0 with switching = "boundary", else 0', lambda v: why is None, why or "")
    )
    poles = _auto("poles", tuple, "poles of the observer gain K (negative reals); auto: from the decay rate")
    decay = gn.get(
        "decay",
        float,
        1.0,
        check=up_to(MAX_GAIN, "1/s", strict_low=True),
        doc="1/s, decay rate of the observer and coupling LMIs",
    )
    c1 = _auto("c1", float, "coupling gain c1; auto: from the LMI")
    c2 = _auto("c2", float, "gain c2 of the discontinuous term c2 sgn(v); auto: measured on the maneuver")
    zeta = gn.get("zeta", float, 1.0, check=up_to(MAX_GAIN, strict_low=True), doc="the leaders' damping factor zeta")
    gn.finish()
    return GainSpec(poles=poles, decay=decay, c1=c1, c2=c2, zeta=zeta, boundary_layer=phi, switching=switching)


def rates(rt: Reader) -> Rates:
    """``[rates]``: the physics, planner and tracker steps, and the log's."""
    out = Rates(
        physics_dt=rt.get("physics_dt", float, 0.002, check=within(1e-5, 0.05, unit="s"), doc="s, MuJoCo's time step"),
        planner_dt=rt.get("planner_dt", float, 0.004, check=positive, doc="s, the planner's RK4 step"),
        tracker_dt=rt.get("tracker_dt", float, 0.002, check=positive, doc="s, period of the drones' trackers"),
        log_dt=rt.get(
            "log_dt",
            float,
            0.02,
            check=within(1e-5, 10.0, unit="s"),
            doc="s, period of the rows of log.npz (swarm plot, render and view read them)",
        ),
    )
    for key in ("planner_dt", "tracker_dt", "log_dt"):
        rt.require(
            key,
            getattr(out, key),
            Check(
                "a whole multiple of physics_dt",
                _multiple_of(out.physics_dt),
                f"must be a whole multiple of physics_dt ({out.physics_dt})",
            ),
        )
    rt.finish()
    return out


def _multiple_of(base: float):
    def ok(v: float) -> bool:
        ratio = v / base
        return not (abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1)

    return ok


def success(sc: Reader) -> Success:
    """``[success]``: the run's pass marks."""
    out = Success(
        max_tracking_error=sc.get(
            "max_tracking_error",
            float,
            0.5,
            check=positive,
            doc="m, largest drone-to-reference distance a passing run may have",
        ),
        planner_error=sc.get(
            "planner_error",
            float,
            1e-3,
            check=positive,
            doc="m, planner-only: largest final leader/follower error of a pass",
        ),
    )
    sc.finish()
    return out
