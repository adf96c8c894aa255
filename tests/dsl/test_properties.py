"""Property tests of the language: any show the schema accepts compiles, or gives a ShowError that
points at a line of the file; the loader and the compiler never raise anything but showctl's
own errors.

The shows are drawn from the schema's own vocabulary (every move, every formation shape, every
time unit, groups, ``parallel``, ``repeat``, ``at``, cues) with values inside the models' bounds,
so most of them pass the schema and reach the compiler; tests/choreo/test_fuzz.py mutates one
hand-written show instead.
"""

from __future__ import annotations

from typing import Any

import pytest
import yaml
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from showctl.choreo.compiler import compile_spec
from showctl.compiled import CompiledShow
from showctl.dsl import load_spec
from showctl.errors import ShowctlError, ShowError

SIZE = 8.0  # half-width of the stage (m)


def _num(lo: float, hi: float) -> st.SearchStrategy[float]:
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False).map(lambda x: round(x, 3))


def _vec(lo: float = -SIZE, hi: float = SIZE, zlo: float = 0.5, zhi: float = 4.0) -> st.SearchStrategy[list[float]]:
    return st.tuples(_num(lo, hi), _num(lo, hi), _num(zlo, zhi)).map(list)


calm = _num(4.0, 12.0)  # long enough for most moves to stay within the platform's limits
durations = st.one_of(
    calm, calm.map(lambda x: f"{x}s"), calm.map(lambda x: f"{x}s"), calm,
    st.integers(50, 9000).map(lambda x: f"{x}ms"),
    st.integers(4, 24).map(lambda x: f"{x} beats"),
    _num(0.25, 4.0).map(lambda x: f"{x} bars"),
    st.sampled_from([0, "0s", "1 beat", "1 bar", 1e-4, "0.5ms", 3600, 0.05]),  # edges: zero (refused), under 1 ms
)
yaws = st.one_of(st.none(), st.sampled_from(["keep", "fixed", "face_center", "face_travel"]), _num(-720, 720),
                 st.fixed_dictionaries({"mode": st.sampled_from(["fixed", "face_center", "face_travel", "keep"])},
                                       optional={"heading": _num(-360, 360), "center": _vec(),
                                                 "min_speed": _num(0.01, 5)}))


def _shapes(n_max: int) -> st.SearchStrategy[dict[str, Any]]:
    helix = st.fixed_dictionaries({"radius": _num(0.1, 6)},
                                  optional={"radius_end": _num(0, 6), "height": _num(-3, 3), "turns": _num(-3, 3),
                                            "center": _vec(-2, 2, -1, 1), "start_angle": _num(-360, 360)})
    return st.one_of(
        st.fixed_dictionaries({"line": st.fixed_dictionaries({"start": _vec(), "end": _vec()})}),
        st.fixed_dictionaries({"grid": st.fixed_dictionaries({}, optional={
            "rows": st.integers(1, 4), "cols": st.integers(1, 4),
            "spacing": st.one_of(_num(0.2, 4), st.tuples(_num(0.2, 4), _num(0.2, 4)).map(list)),
            "plane": st.sampled_from(["xy", "xz", "yz"]), "z": _num(-2, 4)})}),
        st.fixed_dictionaries({"circle": st.fixed_dictionaries({"radius": _num(0.1, 6)}, optional={
            "center": _vec(-2, 2, -1, 1), "start_angle": _num(-360, 360)})}),
        st.fixed_dictionaries({"helix": helix}),
        st.fixed_dictionaries({"spiral": helix}),
        st.fixed_dictionaries({"points": st.lists(_vec(), min_size=1, max_size=n_max + 2)}),
    )


def formations(n_max: int) -> st.SearchStrategy[dict[str, Any]]:
    placement = st.fixed_dictionaries({}, optional={
        "center": _vec(-3, 3, 0, 3),
        "rotation": st.one_of(_num(-360, 360), st.fixed_dictionaries({}, optional={
            "yaw": _num(-360, 360), "pitch": _num(-90, 90), "roll": _num(-90, 90)})),
        "scale": st.one_of(_num(0.2, 3), st.tuples(_num(0.2, 3), _num(0.2, 3), _num(0.2, 3)).map(list)),
    })
    return st.tuples(_shapes(n_max), placement).map(lambda sp: {**sp[0], **sp[1]})


@st.composite
def shows(draw: st.DrawFn) -> dict[str, Any]:
    n = draw(st.integers(1, 5))
    names = draw(st.one_of(st.none(), st.lists(st.sampled_from(["ana", "ben", "cleo", "dan", "eva", "fay"]),
                                               min_size=n, max_size=n, unique=True)))
    fleet: dict[str, Any] = {"names": names} if names else {"count": n}
    fleet_home = draw(st.sampled_from(["default", "line", "list"]))
    if fleet_home == "line":
        fleet["home"] = {"line": {"start": [-SIZE / 2, -SIZE / 2, 0], "end": [SIZE / 2, -SIZE / 2, 0]}}
    elif fleet_home == "list":
        fleet["home"] = [[-SIZE / 2 + 2.0 * i, -SIZE / 2, 0] for i in range(n)]
    refs = list(range(n)) + list(names or [])
    stage: dict[str, Any] = {"geofence": {"min": [-SIZE - 2, -SIZE - 2, 0], "max": [SIZE + 2, SIZE + 2, 6]}}
    stage.update(draw(st.fixed_dictionaries({}, optional={
        "min_separation": _num(0.2, 1.2), "inflation": _num(0.0, 0.5),
        "safety_model": st.sampled_from(["velocity", "position"]),
        "a_max": st.one_of(_num(0.1, 3), st.tuples(_num(0.1, 3), _num(0.1, 3), _num(0.1, 3)).map(list)),
        "peer_model": st.sampled_from(["static", "relative", "reciprocal"]), "sidestep": st.booleans(),
        "braking_lag": st.booleans(), "avoidance": st.sampled_from(["none", "orca"])})))
    doc: dict[str, Any] = {"show": "prop", "stage": stage, "fleet": fleet}
    music = draw(st.one_of(st.none(), *[st.fixed_dictionaries({"bpm": _num(40, 240)}, optional={
        "beats_per_bar": st.integers(1, 8), "offset": _num(0, 2).map(lambda x: f"{x}s")})] * 3))
    if music:
        doc["music"] = music
    forms = draw(st.dictionaries(st.sampled_from(["a", "b", "ring", "wall"]), formations(n), max_size=3))
    if forms:
        doc["formations"] = forms
    groups = draw(st.dictionaries(st.sampled_from(["g1", "g2"]), st.one_of(
        st.lists(st.sampled_from(refs), min_size=1, max_size=n, unique=True),
        st.fixed_dictionaries({}, optional={"start": st.integers(0, n - 1), "stop": st.integers(0, n),
                                            "step": st.integers(1, 3)})), max_size=2))
    if groups:
        doc["groups"] = groups
    cues = draw(st.dictionaries(st.sampled_from(["drop", "end"]), st.one_of(
        _num(0, 40), st.sampled_from(["bar 3", "2:2", "10s", "4 bars"])), max_size=2))
    if cues:
        doc["cues"] = cues
    group_refs = st.one_of(st.sampled_from(["all", *groups]), st.lists(st.sampled_from(refs), min_size=1,
                                                                       max_size=n, unique=True))
    form_refs = st.one_of(st.sampled_from([*forms, "home"] if forms else ["home"]), formations(n))

    def move(depth: int) -> st.SearchStrategy[dict[str, Any]]:
        common = {"yaw": yaws, "group": group_refs}
        moves = [
            st.fixed_dictionaries({"goto": st.one_of(
                st.fixed_dictionaries({"formation": form_refs, "duration": durations},
                                      optional={"keep_order": st.booleans(), "offset": _vec(-1, 1, -1, 1), **common}),
                st.fixed_dictionaries({"formation": form_refs, "speed": _num(0.1, 5)},
                                      optional={"accel": _num(0.1, 5), "height": _num(0.5, 3), **common}))}),
            st.fixed_dictionaries({"hold": st.one_of(durations, st.fixed_dictionaries({"duration": durations},
                                                                                      optional=common))}),
            st.fixed_dictionaries({draw(st.sampled_from(["orbit", "rotate"])): st.fixed_dictionaries(
                {"turns": _num(-3, 3), "duration": durations},
                optional={"center": _vec(-2, 2, 0, 3), "axis": _vec(-1, 1, -1, 1), "ramp": durations,
                          "formation": st.sampled_from([*forms, "nope"]), **common})}),
            st.fixed_dictionaries({"wave": st.fixed_dictionaries(
                {"amplitude": _num(0.01, 1.5), "period": durations, "duration": durations},
                optional={"direction": _vec(-1, 1, -1, 1), "phase_step": _num(-360, 360),
                          "phase_by": st.sampled_from(["index", "x", "y", "angle"]), "ramp": durations, **common})}),
            st.fixed_dictionaries({"path": st.fixed_dictionaries(
                {"waypoints": st.lists(_vec(-2, 2, -1, 1), min_size=1, max_size=4), "duration": durations},
                optional={"relative": st.booleans(), "ramp": durations, **common})}),
            st.fixed_dictionaries({"takeoff": st.fixed_dictionaries({"height": _num(0.3, 3), "duration": durations},
                                                                     optional=common)}),
            st.fixed_dictionaries({"land": st.fixed_dictionaries({"duration": durations}, optional=common)}),
        ]
        if depth < 1:
            moves.append(st.fixed_dictionaries({"repeat": st.fixed_dictionaries(
                {"times": st.integers(1, 3), "do": st.lists(move(depth + 1), min_size=1, max_size=3)})}))
            moves.append(st.fixed_dictionaries({"parallel": st.lists(st.fixed_dictionaries(
                {"group": group_refs, "do": st.lists(move(depth + 1), min_size=1, max_size=2)}),
                min_size=1, max_size=2)}))
        step = st.one_of(*moves)
        timed = st.tuples(step, st.one_of(st.none(), st.none(), st.none(),
                                          st.sampled_from([*cues, "bar 5", "3:1", "12s", 30.0])))
        return timed.map(lambda sa: sa[0] if sa[1] is None else {"at": sa[1], **sa[0]})

    takeoff = {"takeoff": {"height": draw(_num(0.5, 3)), "duration": draw(st.one_of(calm, durations))}}
    middle = draw(st.lists(move(0), max_size=4))
    land = {"land": {"duration": draw(st.one_of(calm, durations))}}
    doc["sequence"] = draw(st.sampled_from([[takeoff, *middle, land], [takeoff, *middle], middle or [land]]))
    return doc


def _accepted(doc: dict[str, Any]):
    """The spec, when the schema accepts the document (else its ShowError must carry a line)."""
    text = yaml.safe_dump(doc, sort_keys=False)
    try:
        return load_spec(text), text
    except ShowError as exc:
        assert exc.line is not None, f"schema error without a line: {exc}"
        return None, text


def _check_compiles_or_names_its_line(doc: dict[str, Any]) -> None:
    spec, text = _accepted(doc)
    assume(spec is not None)
    try:
        show = compile_spec(spec)
    except ShowError as exc:
        assert exc.message
        assert exc.file == "<string>" and exc.line is not None, f"no line for: {exc}\n{text}"
        assert 1 <= exc.line <= text.count("\n") + 1
        return
    except ShowctlError as exc:  # showctl's own, but every problem of a show file is a ShowError
        raise AssertionError(f"{type(exc).__name__} instead of a located ShowError: {exc}\n{text}") from None
    assert isinstance(show, CompiledShow)
    assert show.n_drones == len(doc["fleet"].get("names") or []) or show.n_drones == doc["fleet"].get("count")
    assert show.end_s > show.start_s


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(shows())
def test_an_accepted_show_compiles_or_names_its_line(doc: dict[str, Any]) -> None:
    _check_compiles_or_names_its_line(doc)


@pytest.mark.slow
@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(shows())
def test_many_accepted_shows_compile_or_name_their_line(doc: dict[str, Any]) -> None:
    _check_compiles_or_names_its_line(doc)


@settings(max_examples=25, deadline=None)
@given(shows(), st.data())
def test_a_cut_show_gives_a_show_or_a_located_error(doc: dict[str, Any], data: st.DataObject) -> None:
    """Any prefix of an accepted file (an editor's half-saved file): no exception but ShowError."""
    text = yaml.safe_dump(doc, sort_keys=False)
    cut = text[: data.draw(st.integers(0, len(text)))]
    try:
        compile_spec(load_spec(cut))
    except ShowError as exc:
        assert exc.message and exc.file == "<string>"
