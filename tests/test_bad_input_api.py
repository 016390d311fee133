"""Bad input to the Python API: every public function checks its arguments at the boundary.

A wrong type raises ``TypeError``, a value out of range or without meaning the package's
``SwarmError`` (a ``ValueError``), each naming the argument; numpy scalars and arrays pass where
numbers and lists do. A hypothesis campaign draws arguments of every kind and checks that an
argument the rules accept reaches the flight (or the planner) and any other is refused before it.
"""

import math
import numbers

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

import swarm
import swarm.sweeps as sweeps
from swarm import build, rules
from swarm.errors import ScenarioError, SwarmError, UsageError

SHORT = {"duration": 1.0}


@pytest.fixture(scope="module")
def sc():
    return swarm.load_scenario("paper", overrides=SHORT)


class _Reached(Exception):
    """The arguments passed every check: the call got as far as building the flight."""


@pytest.fixture
def no_flight(monkeypatch):
    """Building a flight or a planner raises :class:`_Reached`: no test here flies."""
    def reached(*args, **kwargs):
        raise _Reached
    monkeypatch.setattr(build, "make_sim", reached)
    monkeypatch.setattr(build, "make_planner", reached)


@pytest.mark.parametrize("call, kind, name", [
    (lambda sc: swarm.fly(sc, timeout=-1), UsageError, "timeout"),
    (lambda sc: swarm.fly(sc, timeout=float("nan")), UsageError, "timeout"),
    (lambda sc: swarm.fly(sc, seed=True), UsageError, "seed"),
    (lambda sc: swarm.fly(sc, seed=2 ** 64), UsageError, "seed"),
    (lambda sc: swarm.fly(sc, noise="0.1"), UsageError, "noise"),
    (lambda sc: swarm.fly(sc, progress="yes"), TypeError, "progress"),
    (lambda sc: swarm.fly(sc, view="8080"), TypeError, "view"),
    (lambda sc: swarm.fly(sc, view=0), UsageError, "view port"),
    (lambda sc: swarm.fly(sc, drone=3), TypeError, "drone"),
    (lambda sc: swarm.fly(sc, references=""), UsageError, "references"),
    (lambda sc: swarm.fly("paper"), TypeError, "scenario"),
    (lambda sc: swarm.plan(sc, order=0), UsageError, "order"),
    (lambda sc: swarm.plan(sc, order="3"), UsageError, "order"),
    (lambda sc: swarm.plan(sc, order=3.0), UsageError, "order"),
    (lambda sc: swarm.plan(sc, switching="sometimes"), UsageError, "switching"),
    (lambda sc: swarm.plan(None), TypeError, "scenario"),
    (lambda sc: swarm.design("paper"), TypeError, "scenario"),
    (lambda sc: swarm.designed_toml("x"), TypeError, "sc"),
    (lambda sc: swarm.load_scenario("paper", overrides=[("noise", 0.1)]), TypeError, "overrides"),
    (lambda sc: swarm.load_scenario("paper", overrides={1: 0.1}), TypeError, "overrides"),
    (lambda sc: swarm.load_scenario(7), TypeError, "name_or_path"),
    (lambda sc: swarm.load_scenario(""), UsageError, "name_or_path"),
])
def test_each_bad_argument_is_refused_naming_it(sc, no_flight, call, kind, name):
    with pytest.raises(kind) as info:
        call(sc)
    text = str(info.value)
    assert text.startswith(name) or f"{name}:" in text or f"{name} " in text, text
    assert "\n" not in text


def test_designed_toml_of_a_scenario_that_was_not_designed_is_refused(sc):
    with pytest.raises(UsageError, match="not a designed scenario"):
        swarm.designed_toml(sc)


def test_numpy_numbers_are_numbers(sc, no_flight):
    """numpy scalars pass where Python numbers do; the checks run before anything is built."""
    with pytest.raises(_Reached):
        swarm.fly(sc, seed=np.int64(3), noise=np.float32(0.01), timeout=np.float64(5.0), view=False)
    with pytest.raises(_Reached):
        swarm.plan(sc, order=np.int32(3), seed=np.uint8(1), noise=np.float64(0.0))
    assert swarm.load_scenario("paper", overrides={"noise": np.float64(0.02)}).noise == 0.02


@pytest.mark.parametrize("kwargs, kind, name", [
    ({"workers": -1}, UsageError, "workers"),
    ({"workers": 0}, UsageError, "workers"),
    ({"workers": 2.5}, UsageError, "workers"),
    ({"workers": 2, "scheduler": "tcp://127.0.0.1:8786"}, UsageError, "workers"),
    ({"seeds": "10"}, TypeError, "seeds"),
    ({"seeds": True}, TypeError, "seeds"),
    ({"seeds": 0}, UsageError, "seeds"),
    ({"seeds": 10 ** 20}, UsageError, "seeds"),
    ({"seeds": [1, 1]}, UsageError, "seeds"),
    ({"seeds": [0, -1]}, UsageError, "seeds"),
    ({"seeds": np.zeros((2, 2), int)}, ValueError, "seeds"),
    ({"timeout": -5}, UsageError, "timeout"),
    ({"timeout": 0}, UsageError, "timeout"),
    ({"progress": None}, TypeError, "progress"),
    ({"figure": "no"}, TypeError, "figure"),
    ({"overrides": [("noise", 0.0)]}, TypeError, "overrides"),
    ({"overrides": {"seed": 3}}, UsageError, "overrides seed"),
    ({"out": 5}, TypeError, "out"),
    ({"out": ""}, UsageError, "out"),
    ({"vary": {}}, UsageError, "vary"),
    ({"vary": {"noise": 0.1}}, TypeError, "vary"),
    ({"vary": {"noise": "0.1"}}, TypeError, "vary"),
    ({"vary": {"noise": []}}, UsageError, "vary noise"),
    ({"vary": {"noise": [0, 0.0]}}, UsageError, "vary noise"),
    ({"vary": {"noise": np.array([0.01, 0.01])}}, UsageError, "vary noise"),
    ({"vary": {"disturbance.wind.velocity": [[0, 2, 0], [0.0, 2.0, 0.0]]}}, UsageError, "vary disturbance"),
    ({"vary": {"seed": [5, 6]}}, UsageError, "vary seed"),
    ({"vary": "noise=0,1"}, TypeError, "vary"),
    ({"vary": {3: [1]}}, TypeError, "vary"),
    ({"scheduler": ""}, UsageError, "--scheduler"),
    ({"scheduler": "foo://bar"}, UsageError, "--scheduler"),
    ({"scheduler": "tcp://"}, UsageError, "--scheduler"),
    ({"scheduler": "not an address"}, UsageError, "--scheduler"),
    ({"scheduler": "tcp://127.0.0.1:1"}, UsageError, "nothing answers"),
    ({"scheduler": 8786}, TypeError, "scheduler"),
])
def test_sweep_arguments_are_refused_before_anything_is_written(tmp_path, kwargs, kind, name):
    args = {"vary": {"noise": [0.0, 0.01]}, "out": tmp_path / "s", "progress": False, **kwargs}
    with pytest.raises(kind) as info:
        swarm.sweep("paper", **args)
    assert name in str(info.value) and "\n" not in str(info.value), str(info.value)
    assert not (tmp_path / "s").exists()


def test_a_sweep_of_numpy_values_is_the_sweep_of_their_numbers(tmp_path, monkeypatch):
    """vary given as numpy arrays (and seeds as an array) give the same cells and run keys as
    the lists of Python numbers."""
    seen = []

    def fake(sc, flown, todo, folder, *rest):
        seen.append(sorted(key for *_, key in todo))
        return {key: {"error": "", "success": True, "run_wall_s": 0.0} for *_, key in todo}
    monkeypatch.setattr(sweeps, "_fly_all", fake)
    a = swarm.sweep("paper", {"noise": np.array([0.0, 0.01])}, seeds=np.arange(2), out=tmp_path / "a",
                    progress=False, figure=False)
    b = swarm.sweep("paper", {"noise": [0, 0.01]}, seeds=[0, 1], out=tmp_path / "b", progress=False, figure=False)
    assert seen[0] == seen[1] and len(seen[0]) == 4
    assert [c["values"] for c in a.cells] == [{"noise": 0.0}, {"noise": 0.01}]
    assert [c["runs"] for c in a.cells] == [c["runs"] for c in b.cells] == [2, 2]


# ----------------------------------------------------------------------------- hypothesis campaign
def _number_like():
    return st.one_of(st.integers(-3, 10), st.floats(allow_nan=True, allow_infinity=True, width=32),
                     st.integers(-3, 10).map(np.int64), st.floats(0, 1).map(np.float64), st.booleans(),
                     st.text(max_size=3), st.none(), st.lists(st.integers(0, 3), max_size=2))


def _accepts(rule: rules.Rule, v) -> bool:
    return v is None or rule.accepts(v)


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(seed=_number_like(), noise=_number_like(), timeout=_number_like(), order=_number_like())
def test_fly_and_plan_reach_the_flight_exactly_when_every_argument_is_valid(sc, no_flight, seed, noise, timeout,
                                                                            order):
    valid = _accepts(rules.SEED, seed) and _accepts(rules.NOISE, noise)
    for call, ok in ((lambda: swarm.fly(sc, seed=seed, noise=noise, timeout=timeout),
                      valid and _accepts(rules.TIMEOUT, timeout)),
                     (lambda: swarm.plan(sc, seed=seed, noise=noise, order=order),
                      valid and _accepts(rules.ORDER, order))):
        try:
            call()
        except _Reached:
            assert ok, (seed, noise, timeout, order)
        except ScenarioError as exc:  # valid arguments, a scenario that cannot run so (the LMI at order 7)
            assert ok and "gains." in str(exc) and "\n" not in str(exc), exc
        except (SwarmError, TypeError) as exc:
            assert not ok, exc
            assert "\n" not in str(exc) and str(exc).split(" ")[0].rstrip(":") in (
                "seed", "noise", "timeout", "order"), str(exc)
        else:
            raise AssertionError("neither refused nor flown")


_KEYS = st.sampled_from(["noise", "disturbance.wind.speed", "disturbance.wind.velocity", "world.start"] * 5 + ["seed"])


def _value(key: str):
    if key == "disturbance.wind.velocity":
        return st.lists(st.sampled_from([0, 0.0, 2, 2.0, -1.5]), min_size=3, max_size=3)
    if key == "world.start":
        return st.sampled_from(["hover", "ground", "sideways"])
    return st.one_of(st.sampled_from([0, 0.0, 0.01, 1, 1.0, 2.5]), st.floats(-1, 3).map(np.float64),
                     st.integers(0, 3).map(np.int64))


@st.composite
def grids(draw):
    keys = draw(st.lists(_KEYS, min_size=1, max_size=2, unique=True))
    def values(k):  # mostly distinct values, sometimes one repeated (as 0 and 0.0, or twice)
        distinct = st.lists(_value(k), min_size=1, max_size=4, unique_by=sweeps.canonical)
        return st.one_of(distinct, distinct, distinct, st.lists(_value(k), min_size=1, max_size=4))
    return {k: draw(values(k)) for k in keys}


@settings(max_examples=60, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(vary=grids(), seeds=st.one_of(st.integers(1, 3), st.integers(1, 3), st.just(0),
                                     st.lists(st.integers(0, 4), min_size=1, max_size=3, unique=True),
                                     st.lists(st.integers(0, 4), max_size=3)))
def test_a_sweep_grid_is_refused_on_one_line_or_gives_one_row_per_run(tmp_path_factory, monkeypatch, vary, seeds):
    """A drawn grid (repeated values, numpy numbers, vectors, words, ``seed``) is refused with one
    line naming the key, or each of its distinct cells times each seed is one row, and the summary
    counts each row once, in its own cell."""
    flown = []

    def fake(sc, tables, todo, folder, *rest):
        flown.extend(key for *_, key in todo)
        return {key: {"error": "", "success": ci % 2 == 0, "run_wall_s": 0.0} for ci, _, _, key in todo}
    monkeypatch.setattr(sweeps, "_fly_all", fake)
    out = tmp_path_factory.mktemp("grid") / "s"
    try:
        res = swarm.sweep("paper", vary, seeds=seeds, out=out, progress=False, figure=False, overrides=SHORT)
    except (SwarmError, TypeError) as exc:
        event(f"refused: {str(exc).split(':')[0][:30]}")
        assert "\n" not in str(exc)
        assert not out.exists()
        return
    event("flown")
    distinct = [{sweeps.canonical(v) for v in vals} for vals in vary.values()]
    n_seeds = seeds if isinstance(seeds, int) else len(seeds)
    assert all(len(d) == len(v) for d, v in zip(distinct, vary.values())) and "seed" not in vary
    assert len(res.rows) == math.prod(len(v) for v in vary.values()) * n_seeds == len(flown)
    assert len({r["key"] for r in res.rows}) == len(res.rows) == len(set(flown))
    assert sum(c["runs"] for c in res.cells) == len(res.rows)
    assert sum(c["successes"] for c in res.cells) == sum(r["success"] for r in res.rows)
    assert all(isinstance(r["seed"], numbers.Integral) for r in res.rows)


# ----------------------------------------------------------------------------- physics that blows up
def test_a_physics_blow_up_writes_nothing_outside_and_is_one_line_of_the_summary(tmp_path, monkeypatch, capfd):
    """A wind of 1e6 m/s (past the file's bound, so set on the dataclass) makes MuJoCo's
    simulation unstable: no MUJOCO_LOG.TXT in the working folder, nothing printed, and its
    warnings are one line of the result's notes and of its summary."""
    import dataclasses

    from swarm.world.disturbance import Wind
    monkeypatch.chdir(tmp_path)
    sc = swarm.load_scenario("paper", overrides=SHORT)
    sc = dataclasses.replace(sc, disturbance=dataclasses.replace(sc.disturbance, wind=Wind(velocity=(1e6, 0, 0))))
    res = swarm.fly(sc)
    assert list(tmp_path.iterdir()) == []
    cap = capfd.readouterr()
    assert "WARNING" not in cap.out + cap.err
    lines = [n for n in res.notes if n.startswith("MuJoCo warnings")]
    assert len(lines) == 1 and "BADQACC" in lines[0] and "unstable" in lines[0], res.notes
    assert lines[0] in res.summary() and not res.success
    calm = swarm.fly(swarm.load_scenario("paper", overrides=SHORT))  # the next flight starts clean
    assert not any(n.startswith("MuJoCo warnings") for n in calm.notes)
