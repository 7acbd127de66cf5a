"""The config's rules across the study's keys (:func:`check` runs them all, the plant's of
:mod:`mexfdi.config.plant` included): windows of at least one sample, bounded grids, names
that are whole file names, a CUSUM whose threshold reaches its ARL, models that do not feed
their outputs back, detectors that cover the campaign's faults, the lecture's tables'
settings; and the study's costs (:mod:`mexfdi.config.costs`)."""

from __future__ import annotations

import itertools
import math
import re
from collections.abc import Mapping
from typing import Any

import numpy as np

from mexfdi import signals
from mexfdi.config.costs import _check_batches, _check_dataset_memory, _check_job_memory
from mexfdi.config.plant import (
    _check_burns,
    _check_fault_times,
    _check_faults,
    _check_inertia,
    _check_sample_time,
    _check_scatter,
    _check_thrusters,
)
from mexfdi.errors import ConfigError
from mexfdi.spacecraft.faults import Fault, FaultError, all_actuator


def _key(path: Any) -> str:
    return ".".join(str(p) for p in path) or "<root>"


#: Most candidate values of a tuning grid (``tuning.sigma_grid``, ``tuning.th_grid``).
MAX_GRID_POINTS = 10_000


#: Finest step of a tuning grid: :func:`mexfdi.stages.thresholds.grid` rounds the values to 6
#: decimals.
MIN_GRID_STEP = 1e-6


def _window(key: str, value: Any, ts: float, horizon: float) -> None:
    v = float(value)
    if v < ts * (1.0 - 1e-9):
        raise ConfigError(
            f"config key {key!r}: value {value!r} is shorter than one sample (ts = {ts!r} s)"
        )
    if v > horizon * (1.0 + 1e-9):
        raise ConfigError(
            f"config key {key!r}: value {value!r} is longer than the run (n_samples × ts = "
            f"{horizon:g} s)"
        )


def _check_windows(cfg: Mapping[str, Any]) -> None:
    """Windows and durations in seconds that become sample counts: one sample up to the run."""
    ts = float(cfg["ts"])
    horizon = ts * int(cfg["n_samples"])
    _window("design.window_s", cfg["design"]["window_s"], ts, horizon)
    burn_in = float(cfg["design"]["burn_in_s"])
    if round(burn_in / ts) >= int(cfg["n_samples"]):
        raise ConfigError(
            f"config key 'design.burn_in_s': value {cfg['design']['burn_in_s']!r} leaves no "
            f"sample of the run (horizon {horizon:g} s, n_samples × ts)"
        )
    _window("failure.torque_window_s", cfg["failure"]["torque_window_s"], ts, horizon)
    _window("tuning.adaptive.window_s", cfg["tuning"]["adaptive"]["window_s"], ts, horizon)
    matched = cfg["tuning"]["matched"]
    for k in ("window_s", "symptom_s", "isolation_s"):
        _window(f"tuning.matched.{k}", matched[k], ts, horizon)
    for name, over in (matched.get("detectors") or {}).items():
        for k in ("window_s", "symptom_s", "isolation_s"):
            if k in over:
                _window(f"tuning.matched.detectors.{name}.{k}", over[k], ts, horizon)
    fc = cfg["tuning"]["fault_cusum"]
    for k in ("bias_window_s", "isolation_s"):
        _window(f"tuning.fault_cusum.{k}", fc[k], ts, horizon)
    if float(fc["lag_s"]) > horizon:
        raise ConfigError(f"config key 'tuning.fault_cusum.lag_s': value {fc['lag_s']!r} is "
                          f"longer than the run (horizon {horizon:g} s, n_samples × ts)")
    ends = [round(float(b) / ts) for b in fc["bins_s"]]
    if ends[0] < 1 or any(b <= a for a, b in itertools.pairwise(ends)):
        # A bin beyond the run is never visited and borrows its mode's covariance: harmless.
        raise ConfigError(f"config key 'tuning.fault_cusum.bins_s': value {fc['bins_s']!r} "
                          f"must ascend from one sample (ts = {ts:g} s), at least one sample "
                          "apart")
    for i, d in enumerate(cfg["design"]["detectors"]):
        for w in d.get("redundancy_windows_s", []):
            _window(f"design.detectors.{i}.redundancy_windows_s", w, ts, horizon)


#: Most samples a time of the plant or a scenario may span: the simulator counts samples in
#: 64-bit integers (10¹² samples is 3000 years at the default ts; a time past the run acts as
#: the run's end).
MAX_TIME_SAMPLES = 10**12


#: Longest dither hold or set-point period, in runs: past the run either acts as the run's
#: length, but the simulator lays its levels out over the whole of it, for every run.
MAX_HOLD_RUNS = 10


def _check_durations(cfg: Mapping[str, Any]) -> None:
    """Times that become sample counts in the simulator, bounded where a typo makes them
    huge: the burns, the rate persistence and the star tracker's period at most
    :data:`MAX_TIME_SAMPLES` samples, the dither hold and the set-point period at most
    :data:`MAX_HOLD_RUNS` runs."""
    ts, n = float(cfg["ts"]), int(cfg["n_samples"])
    rate = float(cfg["sensors"]["star_tracker"]["rate_hz"])
    persistence = float(cfg["failure"]["rate_persistence_s"])
    times = [("failure.rate_persistence_s", persistence, persistence, " is"),
             ("sensors.star_tracker.rate_hz", rate, 1.0 / rate,
              f": its period 1/rate_hz, {1.0 / rate:.3g} s, is")]
    for name, sc in cfg["scenarios"].items():
        times += [(f"scenarios.{name}.burn", sc["burn"], float(b), f": its {b!r} s is")
                  for b in sc["burn"]]
    for key, value, t, what in times:
        if not t / ts <= MAX_TIME_SAMPLES:
            raise ConfigError(
                f"config key {key!r}: value {value!r}{what} {t / ts:.3g} samples (ts = {ts!r} "
                f"s), more than {MAX_TIME_SAMPLES:.0e}: the simulator counts samples in 64-bit "
                "integers"
            )
    for name, sc in cfg["scenarios"].items():
        for k in ("prbs_hold_s", "setpoint_period_s"):
            if not float(sc[k]) <= MAX_HOLD_RUNS * ts * n:
                raise ConfigError(
                    f"config key 'scenarios.{name}.{k}': value {sc[k]!r} is longer than "
                    f"{MAX_HOLD_RUNS} runs (n_samples × ts = {ts * n:g} s): past the run it acts "
                    f"as the run's length, and the simulator would lay it out over "
                    f"{float(sc[k]) / ts:.3g} samples of every run; at most "
                    f"{MAX_HOLD_RUNS * ts * n:g} s"
                )


def _check_grid(key: str, spec: Any) -> None:
    """A ``[start, stop, step]`` grid: ordered, a positive step, at most
    :data:`MAX_GRID_POINTS` values."""
    start, stop, step = (float(x) for x in spec)
    if start > stop:
        raise ConfigError(
            f"config key {key!r}: value {list(spec)} has start {start:g} after stop {stop:g} "
            "(expected [start, stop, step] with start ≤ stop)"
        )
    if not step >= MIN_GRID_STEP:
        raise ConfigError(
            f"config key {key!r}: value {list(spec)} has step {step:g}; the step must be at "
            f"least {MIN_GRID_STEP:g} (the grid's values are rounded to 6 decimals)"
        )
    points = int(np.floor((stop - start) / step + 0.5)) + 1
    if points > MAX_GRID_POINTS:
        raise ConfigError(
            f"config key {key!r}: value {list(spec)} has {points} points, more than "
            f"{MAX_GRID_POINTS}"
        )


def _check_coverage(cfg: Mapping[str, Any]) -> None:
    """Every campaign fault is judged by a detector, and every detector judges some campaign
    fault (else its tables have no row)."""
    dets = cfg["design"]["detectors"]
    campaign = list(cfg["campaign"]["faults"])
    for f in campaign:
        if not any(f in d["faults"] for d in dets):
            have = "; ".join(f"{d['name']}: {', '.join(d['faults'])}" for d in dets)
            raise ConfigError(
                f"config key 'campaign.faults': value {f!r} is in no detector's faults "
                f"(design.detectors.*.faults: {have}); no table would report it"
            )
    for i, d in enumerate(dets):
        if not any(f in campaign for f in d["faults"]):
            raise ConfigError(
                f"config key 'design.detectors.{i}.faults': value {list(d['faults'])} of "
                f"detector {d['name']!r} holds none of campaign.faults ({', '.join(campaign)}): "
                "its tables would have no row"
            )


def _check_fixed(cfg: Mapping[str, Any]) -> None:
    """``tuning.fixed``: values distinct in their setting names. Entries of names that are no
    detector are ignored (an override file cannot remove the base file's entries)."""
    for det, entry in cfg["tuning"]["fixed"].items():
        for kind, values in entry.items():
            seen: dict[str, Any] = {}
            for v in values:
                setting = f"{kind}{float(v):g}"
                if setting in seen:
                    raise ConfigError(
                        f"config key 'tuning.fixed.{det}.{kind}': values {seen[setting]!r} and "
                        f"{v!r} are one setting {setting!r} (they must differ in their first "
                        "six significant digits)"
                    )
                seen[setting] = v


def _check_lecture_tables(cfg: Mapping[str, Any]) -> None:
    """The detectors and ``tuning.fixed`` settings the lecture's tables are computed with."""
    from mexfdi.files import lecture

    names = [d["name"] for d in cfg["design"]["detectors"]]
    fixed = cfg["tuning"]["fixed"]
    off = "or set tables.lecture: false to leave the lecture's tables out"
    for spec in lecture.manifest():
        if spec.detector not in names:
            have = ", ".join(f"design.detectors.{i}.name {n!r}" for i, n in enumerate(names))
            raise ConfigError(
                f"config key 'design.detectors': the lecture's table {spec.id} needs a "
                f"detector named {spec.detector!r} (have: {have}); rename it back {off}"
            )
        if spec.detector not in fixed:
            raise ConfigError(
                f"config key 'tuning.fixed.{spec.detector}' is missing: the lecture's table "
                f"{spec.id} needs its {spec.evaluation} {spec.parameter:g} setting; add it {off}"
            )
        values = fixed[spec.detector].get(spec.evaluation, [])
        if f"{spec.parameter:g}" not in {f"{float(v):g}" for v in values}:
            raise ConfigError(
                f"config key 'tuning.fixed.{spec.detector}.{spec.evaluation}': value "
                f"{list(values)} lacks {spec.parameter:g}, which the lecture's table {spec.id} "
                f"needs; add it {off}"
            )


def lecture_tables(cfg: Mapping[str, Any]) -> bool:
    """Whether the workflow writes the lecture's tables (``tables.lecture``, default true)."""
    return bool((cfg.get("tables") or {}).get("lecture", True))


#: A name that becomes file names: the whole of it (the schema's ``^…$`` also lets a name
#: end in a newline, since Python's ``$`` matches before one).
_NAME = re.compile(r"[A-Za-z0-9_-]{1,64}")


def _check_false_alarm(cfg: Mapping[str, Any]) -> None:
    # The conformal scale is the ⌈(n + 1)(1 − α)⌉-th of n levels (detection.calibration).
    fa = cfg["tuning"]["false_alarm"]
    inv = 1.0 / float(fa["alpha"])  # infinite for a subnormal alpha
    need = math.ceil(inv - 1e-9) - 1 if math.isfinite(inv) else math.inf
    if int(fa["calibration_runs"]) < need:
        raise ConfigError(
            f"config key 'tuning.false_alarm.calibration_runs': value {fa['calibration_runs']} "
            f"cannot bound a per-run false alarm of tuning.false_alarm.alpha {fa['alpha']!r}: "
            f"it needs at least {need} fault-free calibration runs")
    c = cfg["campaign"]
    if int(c["fault_free_runs"]) < int(c["runs"]):
        raise ConfigError(
            f"config key 'campaign.fault_free_runs': value {c['fault_free_runs']} is below "
            f"campaign.runs {c['runs']} (the faulty cells' plants are the first fault-free "
            "runs)")


def _check_names(cfg: Mapping[str, Any]) -> None:
    for section, key in (("ident", "models"), ("design", "detectors")):
        for i, m in enumerate(cfg[section][key]):
            if not _NAME.fullmatch(m["name"]):
                raise ConfigError(f"config key '{section}.{key}.{i}.name': value {m['name']!r} "
                                  "is not 1 to 64 of the characters A-Z a-z 0-9 _ -")


def _check_cusum(cusum: Mapping[str, Any]) -> None:
    """A threshold must reach the CUSUM's in-control ARL: too large a ``k`` alarms more often
    than that even at ``h = 0``."""
    from mexfdi.detection.statistical import cusum_threshold
    from mexfdi.errors import EvaluationError

    try:
        cusum_threshold(float(cusum["arl_samples"]), float(cusum["k"]))
    except EvaluationError as exc:
        raise ConfigError(f"config key 'tuning.cusum.k': value {cusum['k']!r} with "
                          f"tuning.cusum.arl_samples {cusum['arl_samples']!r}: {exc}") from None


def _check_ident(ident: Mapping[str, Any]) -> None:
    # The schema's integers include 2.0; the order sweep counts with them (range()).
    for key in ("orders", "pem_orders", "eiv_orders"):
        for v in ident[key]:
            if not isinstance(v, int):
                raise ConfigError(f"config key 'ident.{key}': value {list(ident[key])} holds "
                                  f"{v!r}, not an integer (write {int(v)})")
    lo, hi = ident["orders"]
    if lo > hi:
        raise ConfigError(f"config key 'ident.orders': value {[lo, hi]} is not [min, max]")
    names = [m["name"] for m in ident["models"]]
    for i, m in enumerate(ident["models"]):
        if names.count(m["name"]) > 1:
            raise ConfigError(f"config key 'ident.models.{i}.name': value {m['name']!r} repeats")
        for key in ("inputs", "outputs", "exclude"):
            for sig in m.get(key, []):
                if sig not in signals.GROUPS and sig not in signals.COLUMNS:
                    raise ConfigError(
                        f"config key 'ident.models.{i}.{key}': value {sig!r} is neither a "
                        f"telemetry group ({', '.join(signals.GROUPS)}) nor a column"
                    )
        # An output fed back as an input is predicted from itself: a model of nothing.
        both = set(_columns(m["outputs"])) & set(_columns(m["inputs"], m.get("exclude", ())))
        if both:
            raise ConfigError(f"config key 'ident.models.{i}.outputs': model {m['name']!r} has "
                              f"{sorted(both)[0]!r} among its inputs too")


def _check_design(cfg: Mapping[str, Any]) -> None:
    models = {m["name"] for m in cfg["ident"]["models"]}
    model_outputs = {m["name"]: _columns(m["outputs"]) for m in cfg["ident"]["models"]}
    model_inputs = {m["name"]: _columns(m["inputs"], m.get("exclude", ()))
                    for m in cfg["ident"]["models"]}
    names = [d["name"] for d in cfg["design"]["detectors"]]
    for i, d in enumerate(cfg["design"]["detectors"]):
        if names.count(d["name"]) > 1:
            raise ConfigError(
                f"config key 'design.detectors.{i}.name': value {d['name']!r} repeats"
            )
        if d["model"] not in models:
            raise ConfigError(
                f"config key 'design.detectors.{i}.model': value {d['model']!r} is not a model "
                f"set of ident.models ({', '.join(sorted(models))})"
            )
        for f in d["faults"]:
            try:
                Fault(f, 0.0)
            except FaultError as exc:
                raise ConfigError(f"config key 'design.detectors.{i}.faults': {exc}") from exc
        _check_outputs(i, d, model_outputs.get(d["model"], []))
        _check_actuator_inputs(i, d, model_inputs.get(d["model"], []))
        for j, pair in enumerate(d.get("redundancy", [])):
            for col in pair:
                if col not in signals.COLUMNS:
                    raise ConfigError(
                        f"config key 'design.detectors.{i}.redundancy.{j}': value {col!r} is "
                        "not a telemetry column"
                    )
            if pair[0] == pair[1]:
                raise ConfigError(
                    f"config key 'design.detectors.{i}.redundancy.{j}': value {pair} pairs a "
                    "channel with itself"
                )
    for name in cfg["tuning"]["matched"].get("detectors", {}):
        if name not in names:
            raise ConfigError(
                f"config key 'tuning.matched.detectors.{name}': no detector of that name in "
                f"design.detectors ({', '.join(names)})"
            )
    t = float(cfg["design"]["onset_s"])
    if round(t / float(cfg["ts"])) >= int(cfg["n_samples"]):
        raise ConfigError(f"config key 'design.onset_s': value {t} is past the horizon")


def _check_actuator_inputs(i: int, d: Mapping[str, Any], inputs: list[str]) -> None:
    """A detector of thruster faults (it gets the actuator-fault CUSUM,
    mexfdi.detection.fault_cusum):
    its model's inputs must carry every one of them."""
    if not all_actuator(d["faults"]):
        return
    for f in (Fault(n, 0.0) for n in d["faults"]):
        if not set(f.input_columns) & set(inputs):
            raise ConfigError(
                f"config key 'design.detectors.{i}.model': model {d['model']!r} has no input "
                f"that carries {f.name} (one of {', '.join(f.input_columns)}), which the "
                "actuator-fault CUSUM of a detector of thruster faults reads"
            )


def _columns(names: Any, exclude: Any = ()) -> list[str]:
    """Group names expanded to their columns, less ``exclude`` (as the identification does,
    :func:`mexfdi.signals.expand`)."""
    names = [names] if isinstance(names, str) else list(names)
    return [c for c in signals.expand(names) if c not in set(exclude)]


def _check_outputs(i: int, d: Mapping[str, Any], model_outputs: list[str]) -> None:
    """A detector's ``outputs``: telemetry columns or groups, none twice; a ``full`` bank
    takes exactly its model's outputs, a ``gos`` bank needs two or more."""
    key = f"design.detectors.{i}.outputs"
    given = d.get("outputs")
    for o in given or []:
        if o not in signals.GROUPS and o not in signals.COLUMNS:
            raise ConfigError(
                f"config key {key!r}: value {o!r} is neither a telemetry group "
                f"({', '.join(signals.GROUPS)}) nor a column"
            )
    outs = _columns(given) if given else model_outputs
    if given and len(set(outs)) != len(outs):
        raise ConfigError(f"config key {key!r}: value {list(given)} names a column twice")
    if d["scheme"] == "full" and given and outs != model_outputs:
        raise ConfigError(
            f"config key {key!r}: value {list(given)}: a 'full' bank uses its model's outputs "
            f"{model_outputs} (model {d['model']!r}); drop outputs or use scheme dos or gos"
        )
    if d["scheme"] == "gos" and len(outs) < 2:
        raise ConfigError(
            f"config key {key!r}: value {outs}: a 'gos' bank (observer i reads every output "
            "but i) needs two or more outputs"
        )


def _check_finite(node: Any, path: list[Any]) -> None:
    # YAML's .nan/.inf are numbers to the schema; no key of the study accepts them.
    if isinstance(node, Mapping):
        for k, v in node.items():
            _check_finite(v, [*path, k])
    elif isinstance(node, list):
        for i, v in enumerate(node):
            _check_finite(v, [*path, i])
    elif isinstance(node, float) and not np.isfinite(node):
        raise ConfigError(f"config key {_key(path)!r}: value {node!r} is not a finite number")


#: The suffixes of telemetry files (:mod:`mexfdi.files.telemetry`).
_TELEMETRY_SUFFIXES = (".parquet", ".mcap")


def _check_telemetry_paths(key: str, patterns: Any) -> None:
    for i, p in enumerate([patterns] if isinstance(patterns, str) else patterns):
        if not str(p).endswith(_TELEMETRY_SUFFIXES):
            where = key if isinstance(patterns, str) else f"{key}.{i}"
            raise ConfigError(f"config key {where!r}: value {p!r} is not a .parquet or .mcap "
                              "file (docs/telemetry.md)")


def _check_column_map(key: str, columns: Mapping[str, str]) -> None:
    """Our columns (the catalogue's, ``run`` and ``time``) to distinct names of the files'."""
    known = {"run", "time", *signals.COLUMNS}
    seen: dict[str, str] = {}
    for ours, theirs in columns.items():
        if ours not in known:
            raise ConfigError(f"config key '{key}.{ours}': {ours!r} is not a catalogue column "
                              "(docs/telemetry.md), run or time")
        if theirs in seen:
            raise ConfigError(f"config key '{key}.{ours}': value {theirs!r} is also the name of "
                              f"{seen[theirs]!r}: each file column names one of ours")
        if theirs in known and theirs != ours and theirs not in columns:
            raise ConfigError(f"config key '{key}.{ours}': value {theirs!r} is our name of "
                              "another column, which is not mapped away")
        seen[theirs] = ours


def _check_datasets(cfg: Mapping[str, Any]) -> None:
    """``datasets``: the files of every dataset when the study reads files, their suffixes,
    and the column map."""
    ds = cfg.get("datasets")
    if not ds:
        return
    files = ds.get("files") or {}
    if ds["source"] == "files":
        for scenario in ("ident", "valid", "tune"):
            if scenario not in files:
                raise ConfigError(f"config key 'datasets.files.{scenario}' is missing "
                                  "(datasets.source is 'files')")
    for scenario, pattern in files.items():
        _check_telemetry_paths(f"datasets.files.{scenario}", pattern)
    _check_column_map("datasets.columns", ds.get("columns") or {})


def _check_detect(cfg: Mapping[str, Any]) -> None:
    det = cfg.get("detect")
    if not det:
        return
    if "telemetry" in det:
        _check_telemetry_paths("detect.telemetry", det["telemetry"])
    _check_column_map("detect.columns", det.get("columns") or {})


def check(cfg: Mapping[str, Any]) -> None:
    """The rules across keys, on a config the schema accepts (:func:`mexfdi.config.validate`).

    Raises
    ------
    ConfigError
        Naming the key and the value.
    """
    _check_finite(cfg, [])
    # Huge values overflow in the checks below: each check then rejects its keys itself.
    with np.errstate(all="ignore"):
        _check_inertia(cfg)
        _check_thrusters(cfg)
        _check_scatter(cfg)
        _check_sample_time(cfg)
        _check_faults(cfg)
        _check_fault_times(cfg)
        _check_batches(cfg)
        _check_false_alarm(cfg)
        _check_windows(cfg)
        _check_durations(cfg)
        for key in ("sigma_grid", "th_grid"):
            _check_grid(f"tuning.{key}", cfg["tuning"][key])
        _check_names(cfg)
        _check_dataset_memory(cfg)
        _check_ident(cfg["ident"])
        _check_cusum(cfg["tuning"]["cusum"])
        _check_design(cfg)
        _check_job_memory(cfg)
        _check_coverage(cfg)
        _check_fixed(cfg)
        _check_datasets(cfg)
        _check_detect(cfg)
        if lecture_tables(cfg):
            _check_lecture_tables(cfg)
        _check_burns(cfg)
