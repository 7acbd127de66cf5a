"""Property-based tests of bad input (issue: nothing silently wrong).

1. The config, walked from ``config/schema.yaml``: every leaf with a bound (and every number,
   string and flag) set to values at the bound, just past it, huge, negative, NaN or
   infinite, of the wrong type, and strings with unicode and control characters. Validation
   either raises a :class:`ConfigError` naming the key, or accepts the config, whose first
   stage then runs without a traceback: the estimates, the study, a finite plant and the
   simulator's set-up and first samples of every scenario.
2. The test study's text results (``thresholds.json``, the detector JSONs, an order sweep,
   ``config.json``) with one digit of a number changed so that the file still parses, and
   sibling files swapped: the reader that consumes them raises one of the project's typed
   errors (:data:`mexfdi.errors.__all__`) or gives what it gives for the unchanged files.
   Where a changed digit is accepted by the reader and changes the result, the case is an
   expected failure; read as a stage reads its inputs (against their lineage records), it
   is caught.
3. Regression tests of the bugs the properties found, and the memory estimates of the design
   and thresholds jobs against the peak RSS measured and their rules' ``mem_mb``.

The examples are derandomised (the same on every run: CI is reproducible) and bounded in
number: the file's tests take about half a minute beside the session's test study.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import itertools
import json
import math
import os
import re
import shutil
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, example, given, settings
from hypothesis import strategies as st

from mexfdi import config, errors, lineage
from mexfdi.config import ConfigError, Study, costs
from mexfdi.detection.detector import Detector, load_configured
from mexfdi.files import telemetry as telemetry_files
from mexfdi.files.thresholds import merge_thresholds, read_thresholds
from mexfdi.spacecraft.simulate import simulate
from mexfdi.stages.models import read_sweep

ROOT = Path(__file__).resolve().parents[1]
FILES = (ROOT / "config" / "config.yaml", ROOT / "config" / "test.yaml")
Path_ = tuple[str | int, ...]

#: The project's typed errors: what a reader may raise for a bad file.
TYPED = tuple(getattr(errors, name) for name in errors.__all__)

#: Derandomised, bounded, no example database: the same examples on every run.
PROPERTY = settings(derandomize=True, database=None, deadline=None,
                    suppress_health_check=[HealthCheck.too_slow,
                                           HealthCheck.function_scoped_fixture])

#: Scales every property's number of examples: CI runs 1; a search for new bugs, e.g.
#: ``MEXFDI_PROPERTY_SCALE=20 pytest tests/test_properties.py``, runs more of the same kind.
SCALE = float(os.environ.get("MEXFDI_PROPERTY_SCALE", "1"))


def examples(n: int) -> int:
    """``n`` examples, times :data:`SCALE`."""
    return max(1, round(n * SCALE))


#: An expected failure stops at its first counter-example: shrinking it costs seconds and
#: shows nothing the message does not.
FIRST_FAILURE = (Phase.explicit, Phase.generate)

LINEAGE = pytest.mark.xfail(
    strict=True,
    reason="lineage: a changed digit that still parses is caught by the lineage records "
           "(issue: nothing silently wrong)",
)


# ============================================================================================
# 1. The config: values at and past every bound of the schema
# ============================================================================================


@functools.cache
def _base() -> dict[str, Any]:
    """config/test.yaml merged over config/config.yaml, as the workflow merges them."""
    return config.merged(*FILES)


@functools.cache
def _schema() -> dict[str, Any]:
    return config.load_schema()


def _resolve(node: Mapping[str, Any]) -> dict[str, Any]:
    """A schema node with its ``$ref`` (to ``definitions``) merged in."""
    out = dict(node)
    while "$ref" in out:
        ref = out.pop("$ref").rsplit("/", 1)[-1]
        out = {**_schema()["definitions"][ref], **out}
    return out


#: Schema keywords that bound a value.
BOUNDS = ("minimum", "maximum", "exclusiveMinimum", "exclusiveMaximum", "enum", "pattern",
          "minItems", "maxItems", "maxLength")


def _leaves(node: Mapping[str, Any], value: Any, path: Path_ = ()) -> Iterator[
        tuple[Path_, dict[str, Any]]]:
    """``(path, schema)`` of every leaf of the schema, at the config's keys: scalars with a
    bound, numbers, strings and booleans, and arrays with a bound on their length. Optional
    keys the base config lacks are leaves too (setting them adds the key); the entries of a
    mapping of names (``scenarios``, ``tuning.fixed``) and of an array are those of the base
    config."""
    s = _resolve(node)
    if s.get("type") == "object" or "properties" in s:
        value = value if isinstance(value, dict) else {}
        props = s.get("properties", {})
        for key, sub in props.items():
            yield from _leaves(sub, value.get(key), (*path, key))
        extra = s.get("additionalProperties")
        if isinstance(extra, dict):
            for key in value:
                if key not in props:
                    yield from _leaves(extra, value[key], (*path, key))
        return
    if s.get("type") == "array":
        if any(b in s for b in BOUNDS):
            yield path, s
        if isinstance(value, list) and "items" in s:
            for i, item in enumerate(value):
                yield from _leaves(s["items"], item, (*path, i))
        return
    if any(b in s for b in BOUNDS) or s.get("type") in ("number", "integer", "string",
                                                       "boolean"):
        yield path, s


@functools.cache
def _leaf_table() -> tuple[tuple[Path_, dict[str, Any]], ...]:
    return tuple(_leaves(_schema(), _base()))


@functools.cache
def _leaf_groups() -> tuple[tuple[tuple[Path_, dict[str, Any]], ...], ...]:
    """The leaves grouped by their place in the schema (list positions alike: the 24
    components of the thrusters' directions are one group), so that every kind of key is as
    likely to be drawn as any other."""
    groups: dict[str, list[tuple[Path_, dict[str, Any]]]] = {}
    for path, s in _leaf_table():
        key = ".".join("*" if isinstance(p, int) else str(p) for p in path)
        groups.setdefault(key, []).append((path, s))
    return tuple(tuple(g) for g in groups.values())


def _get(cfg: Any, path: Path_) -> Any:
    for p in path:
        cfg = cfg[p]
    return cfg


def _old(path: Path_) -> Any:
    try:
        return _get(_base(), path)
    except (KeyError, IndexError, TypeError):
        return None


#: Strings of every kind a name or a label may meet: empty, at and past the 64 characters of
#: a name, control characters (newline, NUL, tab), right-to-left marks and overrides, letters
#: outside ASCII, path separators, a lone surrogate (JSON can hold one, UTF-8 cannot).
STRINGS = ("", "a", "a" * 64, "a" * 65, "a\n", "\na", "a\x00", "\x00", "\t", "a b", "\u202eab",
           "ab\u200f", "\u200e", "é", "名前", "../x", "a/b", ".", "\ud800", "A" * 1000)

#: What every number gets besides its bounds: zero, negative, huge (a typo's extra digits),
#: tiny, non-finite, and values of the wrong type.
NUMBERS = (0, -1, 1e12, 10**9, -1e12, -(10**9), 10**20, 1e300, 1e-300, math.nan, math.inf,
           -math.inf, "1", True, False, None, [1], {})


def _past(bound: float, integer: bool, direction: int) -> float:
    """The value just past ``bound`` in ``direction`` (±1): the next integer, or the next
    float."""
    if integer:
        return bound + direction
    return math.nextafter(bound, direction * math.inf)


def _values(s: Mapping[str, Any], old: Any) -> list[Any]:
    """The values a leaf of schema ``s`` (base value ``old``) is set to: for a number each
    bound, the values just inside and just outside it and a relative 1e-9 outside, then
    :data:`NUMBERS`; for an enum each member and its near misses; for a string
    :data:`STRINGS`; for an array lengths at and past ``minItems`` and ``maxItems`` and a
    long one, of copies of its items."""
    t = s.get("type")
    if t == "array":
        lo, hi = int(s.get("minItems", 0)), s.get("maxItems")
        lengths = {max(lo - 1, 0), lo, lo + 1, 1000} | ({hi, hi + 1} if hi is not None else set())
        items = old if isinstance(old, list) and old else [0]
        return [[copy.deepcopy(items[i % len(items)]) for i in range(n)]
                for n in sorted(lengths)] + [None, "x", {}, 1]
    if "enum" in s:
        out: list[Any] = []
        for m in s["enum"]:
            out.append(m)
            if isinstance(m, str):
                out += [m.upper(), m + "\n", " " + m, m + "\u200f", m + "\x00"]
            else:
                out += [str(m), float(m), True, m + 1, -1]
        return [*out, None, [], 3, "x"]
    bounded = [k for k in ("minimum", "maximum", "exclusiveMinimum", "exclusiveMaximum")
               if k in s]
    if t in ("number", "integer") or bounded:
        integer = t == "integer"
        out = []
        for k in bounded:
            b, inside = s[k], 1 if k in ("minimum", "exclusiveMinimum") else -1
            out += [b, _past(b, integer, inside), _past(b, integer, -inside)]
            if not integer:
                out.append(b - inside * 1e-9 * max(1.0, abs(b)))
        return out + list(NUMBERS) + ([1.5, 2.0, 1e9] if integer else [1, 0.0, -0.0])
    if t == "boolean":
        return [not old, 0, 1, "true", None]
    return [*STRINGS, None, 1, [], ["a"]]


@st.composite
def _mutation(draw: st.DrawFn) -> tuple[Path_, Any]:
    """A leaf and a value for it: one of its :func:`_values` (mostly), or an arbitrary
    number or text of the leaf's kind."""
    path, s = draw(st.sampled_from(draw(st.sampled_from(_leaf_groups()))))
    fixed = _values(s, _old(path))
    if s.get("type") == "string" or "pattern" in s:
        free = st.text(st.characters(codec="utf-8"), max_size=8)
    else:
        free = st.one_of(st.floats(), st.integers(-(10**15), 10**15))
    value = draw(st.one_of(st.sampled_from(fixed), st.sampled_from(fixed), free))
    return path, value


@st.composite
def mutated_configs(draw: st.DrawFn) -> tuple[list[tuple[Path_, Any]], dict[str, Any]]:
    """The base config with one leaf set by :func:`_mutation`, sometimes a second one too (a
    rule across two keys)."""
    changes = draw(st.lists(_mutation(), min_size=1, max_size=2,
                            unique_by=lambda m: m[0]))
    cfg = copy.deepcopy(_base())
    done = []
    for path, value in changes:
        try:
            _get(cfg, path[:-1])[path[-1]] = copy.deepcopy(value)
        except (KeyError, IndexError, TypeError):
            continue  # the first change removed this one's parent
        done.append((path, value))
    return done, cfg


def _dotted(path: Path_) -> str:
    return ".".join(str(p) for p in path)


def _named(paths: list[Path_], message: str) -> bool:
    """The message names one of the changed keys: the key itself or a key of an enclosing
    list (``spacecraft.inertia`` for ``spacecraft.inertia.0.1``: a rule over the whole list),
    as a key of its own, not a part of a longer one."""
    keys = set()
    for path in paths:
        keys.add(_dotted(path))
        keys |= {_dotted(path[:i]) for i in range(1, len(path)) if isinstance(path[i], int)}
    return any(re.search(rf"(?<![\w.]){re.escape(k)}(?![\w])", message) for k in keys)


def _finite(obj: Any, where: str = "plant") -> Iterator[str]:
    """Where a dataclass tree (the plant) holds a NaN or an infinity."""
    if dataclasses.is_dataclass(obj):
        for f in dataclasses.fields(obj):
            yield from _finite(getattr(obj, f.name), f"{where}.{f.name}")
    elif isinstance(obj, np.ndarray) and obj.dtype.kind in "fc":
        if not np.isfinite(obj).all():
            yield where
    elif isinstance(obj, float) and not math.isfinite(obj):
        yield where


#: Samples of each scenario simulated for an accepted config: the simulator's set-up (every
#: time turned into samples, every array laid out) and its first steps.
FIRST_SAMPLES = 20


def _first_stage(cfg: dict[str, Any]) -> None:
    """What the workflow does with a config before any job runs long: the estimates, the
    study, a finite plant, and the first samples of a run of every scenario."""
    assert config.campaign_estimate(cfg)
    for scen in cfg["scenarios"].values():
        assert costs.dataset_memory_mb(int(scen.get("runs", 1)), int(cfg["n_samples"])) > 0
    assert costs.design_memory_mb(cfg) > 0
    for d in cfg["design"]["detectors"]:
        assert costs.thresholds_memory_mb(cfg, d) > 0
    study = Study.of(cfg)
    bad = list(_finite(study.spacecraft))
    assert not bad, f"the plant holds NaN or infinity at {bad}"
    short = dataclasses.replace(study.spacecraft, n_samples=FIRST_SAMPLES)
    for name in cfg["scenarios"]:
        simulate(short, study.scenario(name), study.seed, [0])


def test_the_schema_walk_reaches_every_kind_of_leaf() -> None:
    """The walk is not vacuous: it finds the bounded keys of every section, the optional
    keys the base config lacks, and the entries of the mappings of names."""
    paths = {_dotted(p) for p, _ in _leaf_table()}
    assert len(paths) > 300
    for key in ("seed", "ts", "spacecraft.integrator.substeps", "controller.rate_gyros",
                "ident.models.0.name", "design.detectors.1.redundancy_indicators.0",
                "scenarios.campaign.runs", "tuning.matched.clip", "tuning.fixed.gyro.th.1",
                "tables.lecture", "campaign.fault_times", "sensors.star_tracker.rate_hz"):
        assert key in paths, key


def test_values_sit_at_and_just_past_each_bound() -> None:
    """The generated values hold each bound and its nearest neighbours on both sides."""
    ts = _values(_resolve(_schema()["properties"]["ts"]), 0.1)
    assert 0 in ts and 5e-324 in ts and -5e-324 in ts
    substeps = _values(_schema()["properties"]["spacecraft"]["properties"]["integrator"]
                       ["properties"]["substeps"], 4)
    assert all(v in substeps for v in (0, 1, 2, 99, 100, 101, 2.0))
    names = _values(_schema()["properties"]["ident"]["properties"]["models"]["items"]
                    ["properties"]["name"], "x")
    assert "a" * 64 in names and "a" * 65 in names and "a\n" in names and "\u202eab" in names


def _changed(*changes: tuple[Path_, Any]) -> tuple[list[tuple[Path_, Any]], dict[str, Any]]:
    """An explicit example of :func:`mutated_configs`."""
    cfg = copy.deepcopy(_base())
    for path, value in changes:
        _get(cfg, path[:-1])[path[-1]] = value
    return list(changes), cfg


#: Values of the walk that validation accepted and the first job then broke on, found by a
#: run of every leaf's values (section 3 has a regression test of each): tried on every run,
#: before the generated examples.
FOUND = (
    (("spacecraft", "thrusters", "units", 2, "direction", 0), 1e300),  # ZeroDivisionError
    (("spacecraft", "engine", "direction", 2), 0.0),  # a NaN engine
    (("uncertainty", "inertia_pct"), 30),  # a tune plant J − ΔΔᵀ not positive definite
    (("uncertainty", "products_nm2"), 1e9),
    (("scenarios", "tune", "prbs_hold_s"), 1e9),  # 10¹⁰ samples a run: MemoryError
    (("scenarios", "ident", "setpoint_period_s"), 1e20),  # OverflowError
    (("scenarios", "valid", "burn", 1), 1e20),
    (("failure", "rate_persistence_s"), 1e20),
    (("sensors", "star_tracker", "rate_hz"), 5e-324),  # an infinite period
    # In the rules of the false-alarm calibration: an OverflowError, a message naming
    # another key.
    (("tuning", "false_alarm", "alpha"), 5e-324),
    (("campaign", "fault_free_runs"), 1e9),
)


def _with_found(test: Callable[..., None]) -> Callable[..., None]:
    """``test`` with :data:`FOUND` as explicit examples (those of keys the config has)."""
    for path, value in FOUND:
        if _old(path) is not None:
            test = example(_changed((path, value)))(test)
    return test


@settings(PROPERTY, max_examples=examples(400))
@_with_found
@given(mutated_configs())
def test_a_value_at_or_past_a_bound_is_accepted_or_rejected_by_name(
    m: tuple[list[tuple[Path_, Any]], dict[str, Any]],
) -> None:
    """Validation raises a ConfigError naming a changed key, or accepts the config, whose
    first stage then runs: no traceback at load and no accepted value that the first job
    cannot start with (a NaN plant, a sample count past 64 bits, an array of 10¹⁰ samples)."""
    changes, cfg = m
    try:
        config.validate(cfg)
    except ConfigError as exc:
        assert _named([p for p, _ in changes], str(exc)), f"{changes!r}: {exc}"
        return
    _first_stage(cfg)


# ============================================================================================
# 2. Results files: a changed digit that still parses, swapped siblings
# ============================================================================================


@pytest.fixture(scope="module")
def res(study: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A private copy of the test study's results that the readers below take (the study's
    own files are never touched); lineage records beside them come along."""
    out = tmp_path_factory.mktemp("properties") / "results"
    keep = shutil.ignore_patterns("*.png", "*.mcap", "rerun", "logs", "benchmarks", "campaign",
                                  "timing", "tables", "models")
    shutil.copytree(study / "results", out, ignore=keep)
    return out


@pytest.fixture(scope="module")
def study_cfg(res: Path) -> dict[str, Any]:
    """The test study's resolved config."""
    return config.load(res / "config.json")


#: A JSON string or a JSON number: the numbers are the matches that are not strings.
_JSON_TOKEN = re.compile(r'"(?:[^"\\]|\\.)*"|-?\d+(?:\.\d+)?(?:[eE][+-]?\d+)?')


def json_numbers(text: str) -> list[tuple[int, int]]:
    """``(start, end)`` of every number of a JSON text (digits inside strings excluded)."""
    return [m.span() for m in _JSON_TOKEN.finditer(text) if not m.group().startswith('"')]


def tsv_numbers(text: str, columns: set[str] | None = None) -> list[tuple[int, int]]:
    """``(start, end)`` of every field of a TSV text that is a finite number, in
    ``columns`` (by header name) or in any column."""
    spans = []
    lines = text.splitlines(keepends=True)
    header = lines[0].rstrip("\n").split("\t")
    pos = len(lines[0])
    for line in lines[1:]:
        start = pos
        for name, field in zip(header, line.rstrip("\n").split("\t"), strict=False):
            try:
                ok = math.isfinite(float(field)) and any(c.isdigit() for c in field)
            except ValueError:
                ok = False
            if ok and (columns is None or name in columns):
                spans.append((start, start + len(field)))
            start += len(field) + 1
        pos += len(line)
    return spans


@st.composite
def changed_digit(draw: st.DrawFn, text: str, spans: list[tuple[int, int]]
                  ) -> tuple[int, str]:
    """Where and to what to change one digit of one of the numbers ``spans`` of ``text``, so
    that the number still parses: another digit, and no leading zero made (``10`` never
    becomes ``00``). Drawn as ``(position, digit)``, which a failure report shows whole."""
    start, end = draw(st.sampled_from(spans))
    token = text[start:end]
    i = draw(st.sampled_from([i for i, c in enumerate(token) if c.isdigit()]))
    lead = re.match(r"-?(\d+)", token)
    first = lead is not None and i == lead.start(1) and len(lead.group(1)) > 1
    new = draw(st.sampled_from([d for d in "0123456789" if d != token[i]
                                and not (first and d == "0")]))
    return start + i, new


def _same(a: Any, b: Any) -> bool:
    """Equal results, NaN equal to NaN (JSON of both, sorted keys)."""
    return json.dumps(a, sort_keys=True, default=str) == json.dumps(b, sort_keys=True,
                                                                     default=str)


def _detector_fields(d: Detector) -> tuple[Any, ...]:
    """What the stages take of a detector: its fields and its bank's size."""
    return (d.name, d.faults, d.selected, d.signature.tolist(), d.residual_names, d.window,
            d.burn_in, d.isolation, d.bank.n_components)


def _threshold_reader(res: Path, cfg: dict[str, Any]) -> Callable[[Path], Any]:
    """``thresholds.json`` as the campaign reads it: every detector, every list the length of
    its bank's components."""
    dets = [load_configured(cfg, res / "design" / f"{d['name']}.json")
            for d in cfg["design"]["detectors"]]
    need = {d.name: () for d in dets}
    comps = {d.name: d.bank.n_components for d in dets}
    return lambda p: read_thresholds(p, need, comps)


def _config_reader(res: Path) -> Callable[[Path], Any]:
    """``config.json`` as a stage reads it: loaded (validated again when changed), its study
    built, and the telemetry it reads checked against it (the config hash)."""

    def read(p: Path) -> Any:
        cfg = config.load(p)
        study = Study.of(cfg)
        telemetry_files.read(res / "data" / "ident.parquet", ts=study.ts,
                             n_samples=study.n_samples, expect=study.telemetry_metadata("ident"))
        return cfg

    return read


@dataclasses.dataclass(frozen=True)
class Target:
    """A results file, the reader that consumes it, and where its numbers are."""

    rel: str
    read: Callable[[Path], Any]
    spans: Callable[[str], list[tuple[int, int]]]

    def unchanged(self, res: Path) -> Any:
        """What the reader gives for the unchanged file (read once)."""
        key = (res, self.rel, self.read)
        if key not in _UNCHANGED:
            _UNCHANGED[key] = self.read(res / self.rel)
        return _UNCHANGED[key]


_UNCHANGED: dict[tuple[Path, str, Callable[[Path], Any]], Any] = {}


#: The order sweep's column its reader checks: exactly one selected order.
SWEEP_SELECTED = {"selected"}
SWEEP = "ident/sweep/ss_torque_gyro.tsv"


@pytest.fixture(scope="module")
def targets(res: Path, study_cfg: dict[str, Any]) -> dict[str, Target]:
    """Each results file with its consumer, and (for the order sweep) the columns whose
    digits change."""
    cfg = study_cfg
    scores = set((res / SWEEP).read_text().splitlines()[0].split("\t")) - SWEEP_SELECTED

    def detector(p: Path) -> Any:
        return _detector_fields(load_configured(cfg, p))

    return {
        "config.json": Target("config.json", _config_reader(res), json_numbers),
        "thresholds.json": Target("tuning/thresholds.json", _threshold_reader(res, cfg),
                                  json_numbers),
        "thruster.json": Target("design/thruster.json", detector, json_numbers),
        "gyro.json": Target("design/gyro.json", detector, json_numbers),
        "sweep.selected": Target(SWEEP, read_sweep, lambda t: tsv_numbers(t, SWEEP_SELECTED)),
        "sweep.scores": Target(SWEEP, read_sweep, lambda t: tsv_numbers(t, scores)),
    }


_COPIES = itertools.count()


def _changed_copy(res: Path, rel: str, text: str, work: Path) -> Path:
    """``text`` written as ``rel`` into a fresh folder under ``work`` beside copies of the
    file's siblings (the banks a detector names) and of their lineage records."""
    src = res / rel
    folder = work / f"{next(_COPIES)}" / src.parent.name
    folder.mkdir(parents=True)
    for sibling in src.parent.iterdir():
        if sibling.is_file():
            shutil.copy2(sibling, folder / sibling.name)
    if (src.parent / ".lineage").is_dir():
        shutil.copytree(src.parent / ".lineage", folder / ".lineage")
    bad = folder / src.name
    bad.write_text(text, encoding="utf-8")
    return bad


def _digit_property(res: Path, target: Target, data: st.DataObject, work: Path,
                    unchanged: bool, stage: bool = False) -> None:
    """One digit of ``target`` changed: a typed error, or a result (equal to the unchanged
    file's where ``unchanged``). With ``stage``, the file is first checked against its
    lineage record, as the CLI checks every file a stage is given."""
    text = (res / target.rel).read_text(encoding="utf-8")
    pos, digit = data.draw(changed_digit(text, target.spans(text)))
    bad = _changed_copy(res, target.rel, text[:pos] + digit + text[pos + 1 :], work)
    try:
        if stage:
            lineage.check(bad)
        got = target.read(bad)
    except TYPED:
        return
    if unchanged:
        line = text[:pos].count("\n") + 1
        assert _same(got, target.unchanged(res)), (
            f"{target.rel}, line {line}: {text[pos]!r} → {digit!r} read as another result")


@settings(PROPERTY, max_examples=examples(40))
@pytest.mark.parametrize("name", ["config.json", "thresholds.json", "thruster.json",
                                  "gyro.json", "sweep.selected", "sweep.scores"])
@given(data=st.data())
def test_a_changed_digit_is_a_typed_error_or_a_result(
    res: Path, targets: dict[str, Target], tmp_path: Path, name: str, data: st.DataObject,
) -> None:
    """Whatever digit changes, the reader gives a result or raises one of the project's typed
    errors: never a traceback."""
    _digit_property(res, targets[name], data, tmp_path / "w", unchanged=False)


# The expected failures stop at their first counter-example (FIRST_FAILURE).
@settings(PROPERTY, max_examples=examples(60), phases=FIRST_FAILURE)
@pytest.mark.parametrize("name", [
    # A changed config.json validates again, and its hash is no longer the telemetry's.
    "config.json",
    # The sweep's selected column: 0 → 1 selects two orders, 1 → 0 none, else not 0/1.
    "sweep.selected",
    pytest.param("thresholds.json", marks=LINEAGE),
    pytest.param("thruster.json", marks=LINEAGE),
    pytest.param("gyro.json", marks=LINEAGE),
    pytest.param("sweep.scores", marks=LINEAGE),
])
@given(data=st.data())
def test_a_changed_digit_is_a_typed_error_or_the_same_result(
    res: Path, targets: dict[str, Target], tmp_path: Path, name: str, data: st.DataObject,
) -> None:
    """A digit that changes and still parses is caught (a typed error) or changes nothing the
    reader returns: never a silently different result."""
    _digit_property(res, targets[name], data, tmp_path / "w", unchanged=True)


@settings(PROPERTY, max_examples=examples(30))
@pytest.mark.parametrize("name", ["config.json", "thresholds.json", "thruster.json",
                                  "gyro.json", "sweep.selected", "sweep.scores"])
@given(data=st.data())
def test_a_changed_digit_stops_the_stage_that_reads_it(
    res: Path, targets: dict[str, Target], tmp_path: Path, name: str, data: st.DataObject,
) -> None:
    """Read as a stage reads them, the files of the expected failures above are caught too:
    the CLI checks every file it is given against the lineage record its writer left, and a
    changed digit is another SHA-256 (a typed LineageError)."""
    assert lineage.read_record(res / targets[name].rel) is not None, "no lineage record"
    _digit_property(res, targets[name], data, tmp_path / "w", unchanged=True, stage=True)


def _sets(res: Path, cfg: dict[str, Any]) -> dict[str, tuple[list[str], Callable[[list[Path]],
                                                                                  Any]]]:
    """Sibling files and how the workflow consumes them, all at once: the telemetry each
    stage reads as its scenario's (checked against the metadata it carries), the detector
    JSONs and the thresholds parts as sets keyed by the name inside (the campaign, the
    recordings, the merge), the sweeps merged by model set and order (the vaf table)."""
    study = Study.of(cfg)

    def telemetry(paths: list[Path]) -> Any:
        out = {}
        for scen, p in zip(("ident", "valid", "tune"), paths, strict=True):
            t = telemetry_files.read(p, ts=study.ts, n_samples=study.n_samples,
                                     expect=study.telemetry_metadata(scen))
            out[scen] = t.data.tobytes()
        return out

    def detectors(paths: list[Path]) -> Any:
        return sorted(_detector_fields(load_configured(cfg, p)) for p in paths)

    def parts(paths: list[Path]) -> Any:
        return merge_thresholds(paths)

    def thresholds(paths: list[Path]) -> Any:
        return _threshold_reader(res, cfg)(paths[0])

    def sweeps(paths: list[Path]) -> Any:
        rows = [r for p in paths for r in read_sweep(p)]
        return sorted(rows, key=lambda r: (r["model"], int(r["order"])))

    names = [m["name"] for m in cfg["ident"]["models"]]
    dets = [d["name"] for d in cfg["design"]["detectors"]]
    return {
        "telemetry": ([f"data/{s}.parquet" for s in ("ident", "valid", "tune")], telemetry),
        "detectors": ([f"design/{d}.json" for d in dets], detectors),
        "thresholds parts": ([f"tuning/{d}_thresholds.json" for d in dets], parts),
        "thresholds and a part": (["tuning/thresholds.json",
                                   f"tuning/{dets[0]}_thresholds.json"], thresholds),
        "sweeps": ([f"ident/sweep/{n}.tsv" for n in names], sweeps),
    }


@settings(PROPERTY, max_examples=examples(30))
@given(data=st.data())
def test_swapped_sibling_files_are_a_typed_error_or_the_same_result(
    res: Path, study_cfg: dict[str, Any], tmp_path_factory: pytest.TempPathFactory,
    data: st.DataObject,
) -> None:
    """Two sibling files swapped (ident and valid telemetry, the two detector JSONs, two
    sweeps, the two thresholds parts, thresholds.json and a part): the stage that reads
    them stops on the metadata they carry, or reads them as the same result, each file's
    content being keyed by the name it holds. The copies have no lineage records: these are
    the readers' own defences."""
    kind, (rels, consume) = data.draw(st.sampled_from(sorted(_sets(res, study_cfg).items())))
    i, j = data.draw(st.lists(st.integers(0, len(rels) - 1), min_size=2, max_size=2,
                              unique=True))
    work = tmp_path_factory.mktemp("swap")
    paths = []
    for rel in rels:
        folder = work / Path(rel).parent
        if not folder.exists():
            shutil.copytree(res / Path(rel).parent, folder,
                            ignore=shutil.ignore_patterns(".lineage"))
        paths.append(work / rel)
    ref = consume([res / rel for rel in rels])
    a, b = paths[i], paths[j]
    a.write_bytes((res / rels[j]).read_bytes())
    b.write_bytes((res / rels[i]).read_bytes())
    try:
        got = consume(paths)
    except TYPED:
        return
    assert _same(got, ref), f"{kind}: {rels[i]} and {rels[j]} swapped read as another result"


# ============================================================================================
# 3. Regressions: the bugs the properties found, and the jobs' memory
# ============================================================================================


def _cfg_with(edit: Callable[[dict[str, Any]], Any], files: tuple[Path, ...] = FILES
              ) -> dict[str, Any]:
    cfg: dict[str, Any] = {}
    for p in files:
        cfg = config.merge(cfg, config.read(p))
    edit(cfg)
    return cfg


def _rejects(edit: Callable[[dict[str, Any]], Any], *words: str,
             files: tuple[Path, ...] = FILES) -> str:
    with pytest.raises(ConfigError) as info:
        config.validate(_cfg_with(edit, files))
    for w in words:
        assert w in str(info.value), str(info.value)
    return str(info.value)


def _set(*path: str | int, value: Any) -> Callable[[dict[str, Any]], None]:
    def edit(cfg: dict[str, Any]) -> None:
        _get(cfg, path[:-1])[path[-1]] = value

    return edit


def test_a_direction_too_long_to_normalise_is_rejected() -> None:
    """Was accepted: its norm overflows, the unit vector is zero, and the simulator divided by
    zero (ZeroDivisionError) in every scenario."""
    _rejects(_set("spacecraft", "thrusters", "units", 3, "direction", value=[1e300, 0.0, 0.6]),
             "'spacecraft.thrusters.units.3.direction'", "too long to normalise")
    _rejects(_set("spacecraft", "engine", "direction", value=[0.0, 0.0, 1e300]),
             "'spacecraft.engine.direction'", "too long to normalise")
    _rejects(_set("spacecraft", "thrusters", "units", 0, "direction", value=[1e-170, 1e-170, 0]),
             "'spacecraft.thrusters.units.0.direction'", "is zero", "underflows")


def test_a_zero_engine_direction_is_rejected() -> None:
    """Was accepted (only the thrusters' directions were checked): the engine's force
    direction became NaN and so did every burn."""
    _rejects(_set("spacecraft", "engine", "direction", value=[0.0, 0.0, 0.0]),
             "'spacecraft.engine.direction'", "is zero")
    # Without the engine too: its direction is normalised whatever its thrust.
    _rejects(lambda c: c["spacecraft"]["engine"].update(thrust_n=0.0, direction=[0, 0, 0]),
             "'spacecraft.engine.direction'")


def test_a_scatter_that_breaks_the_plant_is_rejected() -> None:
    """Was accepted: inertia_pct at its schema maximum 30 (and any large products_nm2) drew
    tuning plants whose J − ΔΔᵀ is not positive definite, and the tune dataset stopped on a
    ValueError of the dynamics."""
    _rejects(_set("uncertainty", "inertia_pct", value=30), "'uncertainty.inertia_pct'",
             "spacecraft.flexible.modes", "6σ")
    _rejects(_set("uncertainty", "products_nm2", value=1e9), "'uncertainty.products_nm2'",
             "uncertainty.inertia_pct 3.0")
    # Not stricter than the plant: the study's 3 % and twice that are accepted; a plant
    # without arrays takes 30 %; no scattered scenario, no rule.
    config.validate(_cfg_with(_set("uncertainty", "inertia_pct", value=6.0)))

    def rigid(c: dict[str, Any]) -> None:
        c["uncertainty"]["inertia_pct"] = 30
        c["spacecraft"]["flexible"]["enabled"] = False

    def nominal(c: dict[str, Any]) -> None:
        c["uncertainty"]["inertia_pct"] = 30
        for scen in c["scenarios"].values():
            scen["plant"] = "nominal"

    config.validate(_cfg_with(rigid))
    config.validate(_cfg_with(nominal))


def test_a_huge_dither_hold_or_set_point_period_is_rejected() -> None:
    """Was accepted: the simulator lays a hold or period out over all its samples, and 10⁹ s
    asked for hundreds of GiB (MemoryError), 10²⁰ s overflowed (OverflowError)."""
    for key in ("prbs_hold_s", "setpoint_period_s"):
        _rejects(_set("scenarios", "tune", key, value=1e9), f"'scenarios.tune.{key}'",
                 "longer than 10 runs", "at most 1500 s")
    # Past the run is fine (it acts as the run's length): up to ten runs.
    cfg = _cfg_with(_set("scenarios", "valid", "setpoint_period_s", value=1500.0))
    config.validate(cfg)
    _first_stage(cfg)


@pytest.mark.parametrize(("path", "value", "key"), [
    (("scenarios", "ident", "burn"), [20.0, 1e20], "scenarios.ident.burn"),
    (("failure", "rate_persistence_s"), 1e20, "failure.rate_persistence_s"),
    (("sensors", "star_tracker", "rate_hz"), 5e-324, "sensors.star_tracker.rate_hz"),
    (("sensors", "star_tracker", "rate_hz"), 1e-300, "sensors.star_tracker.rate_hz"),
])
def test_a_time_past_64_bit_samples_is_rejected(path: Path_, value: Any, key: str) -> None:
    """Were accepted: the simulator turns them into sample counts of 64-bit integers, and
    raised OverflowError (a star tracker rate of 5e-324 Hz has an infinite period)."""
    _rejects(_set(*path, value=value), f"'{key}'", "64-bit")


def test_a_burn_past_the_run_is_still_accepted() -> None:
    """The bound is the integers', not the run's: tests and quick looks shorten n_samples
    under the study's burns."""
    cfg = _cfg_with(_set("scenarios", "ident", "burn", value=[20.0, 1e6]))
    config.validate(cfg)
    _first_stage(cfg)


def test_orders_given_as_floats_are_rejected() -> None:
    """Were accepted (the schema's integers include 8.0): the models stage's order sweep
    stopped on range()'s TypeError."""
    _rejects(_set("ident", "orders", value=[1, 8.0]), "'ident.orders'", "8.0", "write 8")
    _rejects(_set("ident", "pem_orders", value=[4.0]), "'ident.pem_orders'")
    _rejects(_set("ident", "eiv_orders", value=[2, 3.0]), "'ident.eiv_orders'")


def _needs(*path: str) -> None:
    if _old(path) is None:
        pytest.skip(f"no {_dotted(path)} in the shipped configs")


def test_a_subnormal_false_alarm_alpha_is_rejected() -> None:
    """Was a traceback at load: 1/alpha is infinite and math.ceil raised OverflowError."""
    _needs("tuning", "false_alarm", "alpha")
    _rejects(_set("tuning", "false_alarm", "alpha", value=5e-324),
             "'tuning.false_alarm.calibration_runs'", "tuning.false_alarm.alpha 5e-324")


def test_too_many_fault_free_shards_name_their_key() -> None:
    """The shard count's message named campaign.runs only, though the fault-free cell's
    runs (campaign.fault_free_runs) made the shards."""
    _needs("campaign", "fault_free_runs")
    _rejects(_set("campaign", "fault_free_runs", value=10**9), "campaign.fault_free_runs",
             "shards")


@pytest.mark.parametrize(("path", "value"), [
    (("scenarios", "ident", "setpoint_deg"), 181.0),
    (("failure", "attitude_deg"), 200.0),
    (("spacecraft", "engine", "tilt_3sigma_deg"), 1e3),
    (("uncertainty", "thruster_misalignment_deg"), 360.0),
    (("ident", "tolerance_pct"), 101.0),
])
def test_angles_and_percentages_past_their_range_are_rejected(path: Path_, value: float
                                                               ) -> None:
    """Schema maxima where a value has a physical range (a typo's extra digit): angles up to
    180°, a tolerance up to 100 %."""
    _rejects(_set(*path, value=value), f"'{_dotted(path)}'", "maximum")


# -- memory of the design and thresholds jobs ------------------------------------------------


def _mem_mb(rule_file: str, rule: str) -> int:
    """The ``mem_mb`` of ``rule`` in ``workflow/rules/<rule_file>``."""
    text = (ROOT / "workflow" / "rules" / rule_file).read_text()
    body = text.split(f"rule {rule}:", 1)[1].split("\nrule ", 1)[0]
    m = re.search(r"mem_mb=(\d+)", body)
    assert m, f"no mem_mb in rule {rule}"
    return int(m.group(1))


def test_the_estimates_limits_are_the_rules_mem_mb() -> None:
    """The limits the estimates are held to are the jobs' own."""
    assert costs.DESIGN_MEM_MB == _mem_mb("design.smk", "design")
    assert costs.THRESHOLDS_MEM_MB == _mem_mb("thresholds.smk", "thresholds_detector")


def test_the_estimates_bound_the_measured_jobs() -> None:
    """The estimates against the peak RSS of the jobs they were fitted to (the ``max_rss`` of
    their benchmark files, MB): never below one, at most a third above (the larger
    detector's slopes stand for both; the design's fit is close)."""
    default = _cfg_with(lambda c: None, FILES[:1])

    def at(section: str, key: str, value: int) -> dict[str, Any]:
        cfg = copy.deepcopy(default)
        cfg[section][key] = value
        return cfg

    test = _cfg_with(lambda c: None)
    # (config, thruster job, gyro job), measured with the false-alarm calibration's batch;
    # the slopes' fits (fault_free_runs 250, tuning.runs 30) were measured before it.
    thresholds = [(test, 340.07, 364.66), (default, 2998.70, 3715.85)]
    for cfg, *rss in thresholds:
        config.validate(cfg)  # every measured study fits
        for d, mb in zip(cfg["design"]["detectors"], rss, strict=True):
            assert mb <= costs.thresholds_memory_mb(cfg, d) <= 1.35 * mb, d["name"]
    design = [(test, 258.63), (default, 519.80), (at("design", "runs", 24), 963.73),
              (at("design", "runs", 16), 727.16)]
    for cfg, mb in design:
        assert mb <= costs.design_memory_mb(cfg) <= 1.1 * mb


@pytest.mark.parametrize(("section", "key", "value", "words"), [
    ("tuning", "fault_free_runs", 1000, ("'tuning.fault_free_runs'", "thresholds job",
                                         "6000 MB")),
    ("tuning", "runs", 100, ("'tuning.runs'", "1760 faulty runs", "design.detectors.0.faults")),
    ("design", "runs", 200, ("'design.runs'", "design job", "4000 MB")),
])
def test_a_job_that_cannot_fit_its_memory_is_refused_at_load(section: str, key: str,
                                                             value: int, words: tuple[str, ...]
                                                             ) -> None:
    """A typo's extra digit in the runs of the default study: refused at load, naming the
    key, the job and its memory, not killed by the scheduler after the jobs before it."""
    _rejects(_set(section, key, value=value), *words, files=FILES[:1])


def test_the_shipped_studies_fit_with_room() -> None:
    """The default study's jobs use at most two thirds of their memory by the estimate."""
    for files in (FILES[:1], FILES):
        cfg = _cfg_with(lambda c: None, files)
        assert costs.design_memory_mb(cfg) < costs.DESIGN_MEM_MB * 2 / 3
        for d in cfg["design"]["detectors"]:
            assert costs.thresholds_memory_mb(cfg, d) < costs.THRESHOLDS_MEM_MB * 2 / 3
