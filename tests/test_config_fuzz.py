"""Fuzzing the config: one leaf of config/test.yaml merged over config/config.yaml (as the
workflow merges them) mutated at a time. Validation either accepts the config or raises a
:class:`ConfigError` whose message names the mutated key, never another exception; an
accepted config round-trips through ``results/config.json`` and gives distinct shard ids.

The examples are derandomised (the same ones on every run) and bounded in number, so the
suite is reproducible and takes seconds.
"""

from __future__ import annotations

import copy
import functools
import math
import re
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mexfdi import config
from mexfdi.campaign.shards import shards
from mexfdi.config import ConfigError
from mexfdi.stages.thresholds import grid

ROOT = Path(__file__).resolve().parents[1]
FILES = (ROOT / "config" / "config.yaml", ROOT / "config" / "test.yaml")
Path_ = tuple[str | int, ...]

FUZZ = settings(max_examples=1500, deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow])


@functools.cache
def _base() -> dict[str, Any]:
    """config/test.yaml merged over config/config.yaml, as the workflow merges them."""
    return config.merged(*FILES)


def _paths(node: Any, path: Path_ = ()) -> Iterator[Path_]:
    """Every node below the root: mappings' keys and lists' positions, leaves and inner."""
    items = node.items() if isinstance(node, dict) else enumerate(node)
    for k, v in items:
        yield (*path, k)
        if isinstance(v, dict | list) and v:
            yield from _paths(v, (*path, k))


PATHS = tuple(_paths(_base()))


def _get(cfg: Any, path: Path_) -> Any:
    for p in path:
        cfg = cfg[p]
    return cfg


def _set(cfg: Any, path: Path_, value: Any) -> None:
    _get(cfg, path[:-1])[path[-1]] = value


def _dotted(path: Path_) -> str:
    return ".".join(str(p) for p in path)


def _named(path: Path_, message: str) -> bool:
    """The message names the mutated key: the key itself or an enclosing list's key
    (``spacecraft.inertia`` for ``spacecraft.inertia.0.1``, ``spacecraft.flexible.modes`` for
    ``spacecraft.flexible.modes.1.coupling.0``: a rule over the whole list), as a key of its
    own (not a part of a longer one)."""
    keys = [_dotted(path)] + [_dotted(path[:i]) for i in range(len(path), 0, -1)
                              if isinstance(path[i - 1], int) and i > 1]
    keys = [k.rsplit(".", 1)[0] if k.rsplit(".", 1)[-1].isdigit() else k for k in keys]
    return any(re.search(rf"(?<![\w.]){re.escape(k)}(?![\w])", message) for k in keys)


def _values(old: Any) -> st.SearchStrategy[Any]:
    """Replacements of a leaf: type swaps, zero, negative, huge, tiny, NaN, empty, long."""
    special = [None, True, False, 0, -1, 0.0, -0.0, 1e-05, 1e-300, 1e30, 10**12, -1e30,
               math.nan, math.inf, -math.inf, "", "x", "x" * 300, [], {}, [1.0, 2.0]]
    derived: list[Any] = []
    if isinstance(old, bool):
        derived = [not old, int(old), str(old)]
    elif isinstance(old, int | float):
        derived = [-old, old * 1e6, old * 1e-6, old / 2, old + 1, float(old), str(old)]
        if isinstance(old, float) and old.is_integer():
            derived.append(int(old))
    elif isinstance(old, str):
        derived = [old.upper(), old + "_", old * 20, [old]]
    elif isinstance(old, list):
        derived = [old[:1], old[1:], old + old[:1], old[::-1]]
    return st.one_of(
        st.sampled_from(special + derived),
        st.floats(allow_nan=True, allow_infinity=True),
        st.integers(min_value=-(10**15), max_value=10**15),
        st.text(max_size=8),
    )


@st.composite
def mutations(draw: st.DrawFn) -> tuple[Path_, Any, dict[str, Any]]:
    path = draw(st.sampled_from(PATHS))
    cfg = copy.deepcopy(_base())
    old = _get(cfg, path)
    new = draw(_values(old))
    _set(cfg, path, copy.deepcopy(new))
    return path, new, cfg


def test_the_fuzzed_base_is_valid() -> None:
    config.validate(copy.deepcopy(_base()))
    assert len(PATHS) > 300


def test_named_matches_keys_not_substrings() -> None:
    assert _named(("ts",), "config key 'ts': value 1000")
    assert not _named(("ts",), "config key 'design.tsx': value 1")
    assert not _named(("seed",), "config key 'campaign.seed_x': value 1")
    assert _named(("spacecraft", "inertia", 0, 1), "config key 'spacecraft.inertia': asym")
    assert _named(("a", "modes", 1, "coupling", 0), "config key 'a.modes': too strong")
    assert not _named(("a", "modes", 1, "coupling", 0), "config key 'a': too strong")
    assert not _named(("design", "window_s"), "config key 'design.window_s_x'")


@FUZZ
@given(mutations())
def test_a_mutated_leaf_is_accepted_or_rejected_by_name(
    m: tuple[Path_, Any, dict[str, Any]],
) -> None:
    path, new, cfg = m
    try:
        config.validate(cfg)
    except ConfigError as exc:
        assert _named(path, str(exc)), f"{_dotted(path)} = {new!r}: {exc}"
        return
    # Accepted: the cheap stages run. The resolved config round-trips exactly and the
    # campaign's shard ids are distinct; the tuning grids are non-empty.
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "config.json"
        config.write_resolved(cfg, out)
        assert config.load(out) == cfg
    ids = [s.id for s in shards(cfg)]
    assert len(set(ids)) == len(ids)
    for key in ("sigma_grid", "th_grid"):
        assert grid(cfg["tuning"][key]).size >= 1


@FUZZ
@given(st.sampled_from([p for p in PATHS if isinstance(_get(_base(), p), dict | list)]))
def test_a_removed_or_emptied_section_is_rejected_or_accepted_by_name(path: Path_) -> None:
    for value in ([], {}, None):
        cfg = copy.deepcopy(_base())
        _set(cfg, path, value)
        try:
            config.validate(cfg)
        except ConfigError as exc:
            assert _named(path, str(exc)), f"{_dotted(path)} = {value!r}: {exc}"
    cfg = copy.deepcopy(_base())
    parent = _get(cfg, path[:-1])
    if isinstance(parent, dict):
        del parent[path[-1]]
        try:
            config.validate(cfg)
        except ConfigError as exc:
            assert _named(path, str(exc)), f"{_dotted(path)} removed: {exc}"
