"""Loading and validating the study configuration.

The schema (``config/schema.yaml``) fixes the shape and the ranges; :func:`validate` adds the
checks a schema cannot state, once, at load: a positive-definite inertia, a thruster layout that
can produce every torque, a sample time the attitude loop and the integrator can run at, fault
times inside the horizon and distinct at the precision of the shard ids, windows of at least
one sample, bounded grids, detectors that cover the campaign's faults, and the settings the
lecture's tables need (unless ``tables.lecture`` is false). Every error is a
:class:`ConfigError` whose message names the key and the offending value.
"""

from __future__ import annotations

import functools
import hashlib
import itertools
import json
import math
import os
import re
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import yaml

from mexfdi import signals
from mexfdi.errors import ConfigError
from mexfdi.fileio import write_text
from mexfdi.spacecraft.faults import Fault, FaultError, all_actuator
from mexfdi.spacecraft.params import Flexible, Thrusters
from mexfdi.spacecraft.thrusters import allocation_table, torque_per_newton
from mexfdi.telemetry import first_offence

if TYPE_CHECKING:
    import jsonschema

#: The schema shipped with the workflow.
SCHEMA_PATH = Path(__file__).resolve().parents[2] / "config" / "schema.yaml"

#: Most candidate values of a tuning grid (``tuning.sigma_grid``, ``tuning.th_grid``).
MAX_GRID_POINTS = 10_000
#: Finest step of a tuning grid: :func:`mexfdi.stages.thresholds.grid` rounds the values to 6
#: decimals.
MIN_GRID_STEP = 1e-6
#: RK4's stability limit on the imaginary axis, |h·λ| ≤ 2√2.
RK4_LIMIT = 2.0 * np.sqrt(2.0)


def _key(path: Any) -> str:
    return ".".join(str(p) for p in path) or "<root>"


def load_schema(path: str | os.PathLike[str] = SCHEMA_PATH) -> dict[str, Any]:
    """The JSON schema of the configuration, as a dictionary."""
    with open(path) as f:
        return yaml.safe_load(f)


@functools.cache
def _validator(path: str) -> jsonschema.Draft202012Validator:
    # Parsing the schema's YAML dominates a validation: once per process. Imported here: a
    # stage reading a stamped resolved config (load) never validates it again.
    import jsonschema

    return jsonschema.Draft202012Validator(load_schema(path))


def merge(base: Mapping[str, Any], override: Mapping[str, Any]) -> dict[str, Any]:
    """Deep merge of two configs, ``override`` winning (as Snakemake merges ``--configfile``)."""
    out = dict(base)
    for k, v in override.items():
        out[k] = (
            merge(out[k], v) if isinstance(v, Mapping) and isinstance(out.get(k), Mapping) else v
        )
    return out


def read(path: str | os.PathLike[str]) -> Any:
    """The content of one config file: JSON for ``*.json`` and for ``-`` (standard input:
    the workflow passes its merged config so), YAML otherwise.

    JSON is parsed as JSON, never as YAML: PyYAML reads YAML 1.1, where the JSON number
    ``1e-05`` (no dot in the mantissa) is a string, so a YAML loader would not give back what
    :func:`write_resolved` wrote.

    Raises
    ------
    ConfigError
        Naming the file, when it cannot be read or parsed.
    """
    name = os.fspath(path)
    what = "the config on standard input" if name == "-" else f"config file {name!r}"
    try:
        if name == "-":
            return json.loads(sys.stdin.buffer.read().decode("utf-8"))
        with open(path, encoding="utf-8") as f:
            if Path(name).suffix.lower() == ".json":
                return json.load(f)
            return yaml.safe_load(f)
    except OSError as exc:
        raise ConfigError(f"cannot read {what}: {exc}") from exc
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{what} is not UTF-8 text: {exc}") from exc
    except json.JSONDecodeError as exc:
        raise ConfigError(f"{what} is not valid JSON: {exc}") from exc
    except (yaml.YAMLError, RecursionError) as exc:
        raise ConfigError(f"{what} is not valid YAML: {exc}") from exc


def load(*paths: str | os.PathLike[str]) -> dict[str, Any]:
    """Load and merge YAML/JSON config files (later files override), then validate.

    Files ending in ``.json`` (the resolved ``results/config.json``) are read as JSON, the
    others as YAML (:func:`read`). A single file whose stamp (:func:`stamp_path`, written by
    :func:`write_resolved`) is the digest of its content under this validator and schema
    (:func:`validation_digest`) has been validated already and is not checked again: every
    stage of the workflow reads such a file. Any other content, an edit of the file included,
    is validated.

    Raises
    ------
    ConfigError
    """
    cfg: dict[str, Any] = {}
    for p in paths:
        part = read(p)
        if not isinstance(part, dict):
            raise ConfigError(f"config file {os.fspath(p)!r} must hold a mapping, got {part!r}")
        cfg = merge(cfg, part)
    if not (len(paths) == 1 and _stamped(paths[0], cfg)):
        validate(cfg)
    return cfg


def stamp_path(path: str | os.PathLike[str]) -> Path:
    """The validation stamp beside a resolved config: ``<path>.validated``."""
    p = Path(path)
    return p.with_name(p.name + ".validated")


def validation_digest(cfg: Mapping[str, Any]) -> str:
    """SHA-256 of a config's canonical form together with the schema and the source of this
    module (the validator): a stamp of it vouches for this content under these checks only."""
    h = hashlib.sha256()
    for part in (SCHEMA_PATH.read_bytes(), Path(__file__).read_bytes(), canonical(cfg).encode()):
        h.update(hashlib.sha256(part).digest())
    return h.hexdigest()


def _stamped(path: str | os.PathLike[str], cfg: Mapping[str, Any]) -> bool:
    try:
        text = stamp_path(path).read_text(encoding="ascii")
    except (OSError, UnicodeDecodeError):
        return False
    return text.strip() == validation_digest(cfg)


def validate(cfg: Mapping[str, Any]) -> None:
    """Check a configuration against the schema and the physical constraints.

    Raises
    ------
    ConfigError
        Naming the key and the value.
    """
    validator = _validator(os.fspath(SCHEMA_PATH))
    errors = sorted(validator.iter_errors(cfg), key=lambda e: (len(e.path), list(map(str, e.path))))
    if errors:
        e = errors[0]
        if e.validator == "required":
            missing = e.message.split("'")[1] if "'" in e.message else e.message
            raise ConfigError(f"config key {_key([*e.path, missing])!r} is missing")
        if e.validator == "additionalProperties":
            raise ConfigError(f"config key {_key(e.path) or '<root>'!r}: {e.message}")
        hint = ""
        if e.validator == "type" and isinstance(e.instance, str) and _is_number(e.instance):
            hint = (f" (YAML 1.1 reads {e.instance} as a string: write it with a dot in the "
                    f"mantissa, e.g. {float(e.instance):.1e})")
        raise ConfigError(
            f"config key {_key(e.path)!r}: value {e.instance!r} is invalid: {e.message}{hint}"
        )

    _check_finite(cfg, [])
    # Huge values overflow in the checks below: each check then rejects its keys itself.
    with np.errstate(all="ignore"):
        _check_inertia(cfg)
        _check_thrusters(cfg)
        _check_sample_time(cfg)
        _check_faults(cfg)
        _check_fault_times(cfg)
        _check_batches(cfg)
        _check_windows(cfg)
        for key in ("sigma_grid", "th_grid"):
            _check_grid(f"tuning.{key}", cfg["tuning"][key])
        _check_names(cfg)
        _check_dataset_memory(cfg)
        _check_ident(cfg["ident"])
        _check_cusum(cfg["tuning"]["cusum"])
        _check_design(cfg)
        _check_coverage(cfg)
        _check_fixed(cfg)
        if lecture_tables(cfg):
            _check_lecture_tables(cfg)
        _check_burns(cfg)


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _eigvalsh(M: np.ndarray) -> np.ndarray:
    """Eigenvalues of a symmetric matrix; NaN where they cannot be computed (overflow)."""
    try:
        return np.linalg.eigvalsh(M)
    except ValueError:  # LinAlgError included: non-finite entries after an overflow
        return np.full(M.shape[0], np.nan)


def _check_inertia(cfg: Mapping[str, Any]) -> None:
    """A physical inertia: symmetric, positive definite, and the arrays' couplings below it."""
    J = np.asarray(cfg["spacecraft"]["inertia"], dtype=float)
    if not np.allclose(J, J.T):
        raise ConfigError(f"config key 'spacecraft.inertia': value {J.tolist()} is not symmetric")
    eig = _eigvalsh(J)
    if not eig.min() > 0.0:
        raise ConfigError(
            f"config key 'spacecraft.inertia': value {J.tolist()} is not positive definite "
            f"(eigenvalues {np.round(eig, 3).tolist()} kg·m²)"
        )
    # Triangle inequality of principal moments: a physical body cannot violate it.
    if eig[0] + eig[1] < eig[2] * (1.0 - 1e-9):
        raise ConfigError(
            f"config key 'spacecraft.inertia': principal moments {np.round(eig, 3).tolist()} "
            "violate the triangle inequality (no physical body has them)"
        )
    delta = Flexible.from_config(cfg["spacecraft"]["flexible"]).delta
    if delta.size and not _eigvalsh(J - delta @ delta.T).min() > 0.0:
        raise ConfigError(
            "config key 'spacecraft.flexible.modes': the couplings exceed the inertia "
            "(J − ΔΔᵀ is not positive definite)"
        )


def _check_thrusters(cfg: Mapping[str, Any]) -> None:
    """Thruster directions not zero, and a layout that can produce every torque."""
    for i, u in enumerate(cfg["spacecraft"]["thrusters"]["units"]):
        if np.linalg.norm(u["direction"]) == 0.0:
            raise ConfigError(
                f"config key 'spacecraft.thrusters.units.{i}.direction': "
                f"value {u['direction']} is zero"
            )
    th = cfg["spacecraft"]["thrusters"]
    thrusters = Thrusters.from_config(th)
    try:
        allocation_table(
            torque_per_newton(
                thrusters.positions,
                thrusters.directions,
                np.asarray(cfg["spacecraft"]["center_of_mass"], dtype=float),
            ),
            thrusters.force_n,
        )
    except ValueError as exc:
        raise ConfigError(
            f"config key 'spacecraft.thrusters.units' (with spacecraft.thrusters.force_n "
            f"{th['force_n']!r} and spacecraft.center_of_mass "
            f"{cfg['spacecraft']['center_of_mass']!r}): {exc}"
        ) from exc


def _check_faults(cfg: Mapping[str, Any]) -> None:
    """The campaign's faults are known, their times inside the horizon."""
    ts, n = float(cfg["ts"]), int(cfg["n_samples"])
    horizon = ts * n
    for name in cfg["campaign"]["faults"]:
        try:
            Fault(name, 0.0)
        except FaultError as exc:
            raise ConfigError(f"config key 'campaign.faults': {exc}") from exc
    for t in cfg["campaign"]["fault_times"]:
        try:
            Fault(cfg["campaign"]["faults"][0], float(t)).check_horizon(ts, n)
        except FaultError as exc:
            raise ConfigError(
                f"config key 'campaign.fault_times': value {t} is past the horizon {horizon:g} s "
                f"(n_samples × ts)"
            ) from exc


def _check_burns(cfg: Mapping[str, Any]) -> None:
    for name, sc in cfg["scenarios"].items():
        b0, b1 = sc["burn"]
        if b1 < b0:
            raise ConfigError(
                f"config key 'scenarios.{name}.burn': value {sc['burn']} ends before it starts"
            )


def lecture_tables(cfg: Mapping[str, Any]) -> bool:
    """Whether the workflow writes the lecture's tables (``tables.lecture``, default true)."""
    return bool((cfg.get("tables") or {}).get("lecture", True))


def loop_spectral_radius(bandwidth: float, damping: float, integral_time: float,
                         ts: float) -> float:
    """Spectral radius of one axis of the attitude loop sampled at ``ts``.

    The model of the flight software's loop on a rigid axis: the torque demand held over the
    control cycle, the attitude sampled at the cycle start, the rate from the gyro's angle
    increment over the last cycle (the integrating gyro), a PID with ``ω_n``, ``ζ`` and the
    integral time as in :meth:`mexfdi.spacecraft.Spacecraft.from_config` (gains per unit
    inertia). Below 1 the sampled loop is stable; at 1 or above every run diverges.
    """
    w, z, T = float(bandwidth), float(damping), float(ts)
    kp, kd, ki = w * w, 2.0 * z * w, w * w / float(integral_time)
    # State [θ_k, ω_k, θ_{k−1}, ∫θ]; u_k = −kp θ_k − kd (θ_k − θ_{k−1})/T − ki ∫θ.
    A = np.array([[1.0, T, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0],
                  [T, 0.0, 0.0, 1.0]])
    B = np.array([[T * T / 2.0], [T], [0.0], [0.0]])
    K = np.array([[kp + kd / T, 0.0, -kd / T, ki]])
    with np.errstate(all="ignore"):
        M = A - B @ K
    if not np.isfinite(M).all():
        return math.inf
    try:
        return float(np.max(np.abs(np.linalg.eigvals(M))))
    except np.linalg.LinAlgError:
        return math.inf


def fastest_mode_rad_s(cfg: Mapping[str, Any]) -> float:
    """Highest natural frequency of the free spacecraft with its flexible arrays, rad/s.

    The clamped modes stiffen when the body is free to counter-rotate: the frequencies are
    those of ``K v = ω² M v`` with ``M = [[J, Δ], [Δᵀ, I]]``, ``K = diag(0, Ω²)``. Zero for a
    rigid body.
    """
    fl = Flexible.from_config(cfg["spacecraft"]["flexible"])
    if fl.omega.size == 0:
        return 0.0
    from scipy.linalg import eigh

    J = np.asarray(cfg["spacecraft"]["inertia"], dtype=float)
    k = fl.omega.size
    M = np.block([[J, fl.delta], [fl.delta.T, np.eye(k)]])
    Kmat = np.zeros((3 + k, 3 + k))
    Kmat[3:, 3:] = np.diag(fl.omega**2)
    try:
        with np.errstate(all="ignore"):
            lam = eigh(Kmat, M, eigvals_only=True)
    except (ValueError, np.linalg.LinAlgError):  # overflow to non-finite entries
        return math.inf
    top = float(lam.max())
    return math.inf if math.isnan(top) else math.sqrt(max(top, 0.0))


def _check_sample_time(cfg: Mapping[str, Any]) -> None:
    """The attitude loop and the integrator must be stable at ``ts`` (else the simulation
    fails every run or yields NaN)."""
    ts = float(cfg["ts"])
    co = cfg["controller"]
    for axis, w in zip("xyz", co["bandwidth_rad_s"], strict=True):
        rho = loop_spectral_radius(w, co["damping"], co["integral_time_s"], ts)
        if not rho < 1.0:
            raise ConfigError(
                f"config key 'ts': value {ts!r} is too long a control cycle for the {axis} "
                f"axis (controller.bandwidth_rad_s {w!r}, controller.damping "
                f"{co['damping']!r}, controller.integral_time_s {co['integral_time_s']!r}): "
                f"the sampled attitude loop is unstable (spectral radius {rho:.3g} ≥ 1, "
                f"ω_n·ts = {w * ts:.3g}); shorten ts or lower the bandwidth"
            )
    substeps = int(cfg["spacecraft"]["integrator"]["substeps"])
    w_max = fastest_mode_rad_s(cfg)
    h = ts / substeps
    if not h * w_max <= RK4_LIMIT:
        modes = cfg["spacecraft"]["flexible"]["modes"]
        i = int(np.argmax([m["frequency_hz"] for m in modes]))
        raise ConfigError(
            f"config key 'ts': value {ts!r} with spacecraft.integrator.substeps {substeps} "
            f"gives RK4 steps of {h:.3g} s, too long for the fastest flexible mode "
            f"({w_max:.3g} rad/s free, spacecraft.flexible.modes.{i}.frequency_hz "
            f"{modes[i]['frequency_hz']!r} clamped, with spacecraft.flexible.modes' couplings "
            f"and spacecraft.inertia): h·ω = {h * w_max:.3g} > 2√2 and the integration diverges; "
            f"raise spacecraft.integrator.substeps to at least "
            f"{math.ceil(ts * w_max / RK4_LIMIT) if math.isfinite(w_max) else 'more'} or "
            "shorten ts"
        )


def _check_fault_times(cfg: Mapping[str, Any]) -> None:
    """Fault times are distinct in the shard ids (``{t:g}``) and on the sample grid."""
    ts = float(cfg["ts"])
    seen_id: dict[str, float] = {}
    seen_k: dict[int, float] = {}
    for t in cfg["campaign"]["fault_times"]:
        tid = f"{float(t):g}"
        if tid in seen_id:
            raise ConfigError(
                f"config key 'campaign.fault_times': values {seen_id[tid]!r} and {t!r} share "
                f"the shard id time {tid!r} (fault times must differ in their first six "
                "significant digits)"
            )
        seen_id[tid] = t
        k = Fault("Gyro1Null", float(t)).onset_sample(ts)
        if k in seen_k:
            raise ConfigError(
                f"config key 'campaign.fault_times': values {seen_k[k]!r} and {t!r} fall on "
                f"the same sample {k} (ts = {ts!r} s): they are one experiment"
            )
        seen_k[k] = t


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


#: Telemetry one simulated batch (a cell, a shard) may hold, GiB: a stage holds a batch's
#: telemetry and its residuals at once, and a few times this fits a workstation's memory.
MAX_BATCH_GIB = 4.0
#: Campaign shards: each is a file (and under the SLURM profile a Snakemake job); beyond this
#: the DAG alone takes minutes and gigabytes to build.
MAX_SHARDS = 100_000


def _check_batches(cfg: Mapping[str, Any]) -> None:
    n = int(cfg["n_samples"])
    per_run = n * len(signals.COLUMNS) * 8 / 2**30
    c, t = cfg["campaign"], cfg["tuning"]
    for key, runs in (("campaign.batch_runs",
                       min(int(c["batch_runs"]), int(c["shard_size"]), int(c["runs"]))),
                      ("tuning.runs", int(t["runs"])),
                      ("tuning.fault_free_runs", int(t["fault_free_runs"])),
                      ("tuning.validation_runs", int(t["validation_runs"])),
                      ("design.runs", int(cfg["design"]["runs"]))):
        if runs * per_run > MAX_BATCH_GIB:
            raise ConfigError(
                f"config key {key!r}: value {runs} runs of n_samples {n} is "
                f"{runs * per_run:.1f} GiB of telemetry in one batch (at most "
                f"{MAX_BATCH_GIB:g} GiB; fewer runs, or for the campaign a smaller batch_runs)"
            )
    chunks = -(-int(c["runs"]) // int(c["shard_size"]))
    count = chunks * (1 + len(c["faults"]) * len(c["fault_times"]))
    if count > MAX_SHARDS:
        raise ConfigError(
            f"config key 'campaign.runs': value {c['runs']} in shards of campaign.shard_size "
            f"{c['shard_size']} makes {count} shards (at most {MAX_SHARDS}; a larger "
            "shard_size)"
        )


#: A name that becomes file names: the whole of it (the schema's ``^…$`` also lets a name
#: end in a newline, since Python's ``$`` matches before one).
_NAME = re.compile(r"[A-Za-z0-9_-]{1,64}")


#: Memory of a datasets job (the rule's ``mem_mb``), MB, and what it takes: the interpreter
#: and libraries, and per sample of a run its telemetry and the simulator's and the files'
#: copies of it (measured on the tune scenario: 24 runs × 10 000 samples took 318 MB more
#: than 8 runs).
DATASETS_MEM_MB = 2000
_DATASETS_BASE_MB, _BYTES_PER_SAMPLE = 260.0, 1400.0


def dataset_memory_mb(runs: int, n_samples: int) -> float:
    """Estimated peak memory of the datasets job of a scenario, MB."""
    return _DATASETS_BASE_MB + runs * n_samples * _BYTES_PER_SAMPLE / 1e6


def _check_dataset_memory(cfg: Mapping[str, Any]) -> None:
    n = int(cfg["n_samples"])
    for name, scen in cfg["scenarios"].items():
        runs = int(scen.get("runs", 1))
        need = dataset_memory_mb(runs, n)
        if need > DATASETS_MEM_MB:
            fit = int((DATASETS_MEM_MB - _DATASETS_BASE_MB) * 1e6 / (n * _BYTES_PER_SAMPLE))
            raise ConfigError(
                f"config key 'scenarios.{name}.runs': value {runs} needs about {need / 1e3:.1f} "
                f"GB in one datasets job ({runs} runs × {n} samples), more than its "
                f"{DATASETS_MEM_MB} MB: at most {fit} runs of {n} samples fit")


#: CPU of one Monte-Carlo run, simulated and judged under every setting, ms
#: (``benchmarks/bench_campaign.py --jobs`` on the default study).
MS_PER_RUN = 15.0


def campaign_runs(cfg: Mapping[str, Any]) -> int:
    """Monte-Carlo runs of the campaign: every faulty cell's and the fault-free cell's."""
    c = cfg["campaign"]
    return int(c["runs"]) * (len(c["faults"]) * len(c["fault_times"]) + 1)


def campaign_cpu_hours(cfg: Mapping[str, Any]) -> float:
    """The campaign's CPU at :data:`MS_PER_RUN`, hours."""
    return campaign_runs(cfg) * MS_PER_RUN / 3.6e6


def campaign_estimate(cfg: Mapping[str, Any]) -> str:
    """The campaign's size in a line: its runs and their CPU."""
    return (f"campaign: {campaign_runs(cfg)} Monte-Carlo runs, about "
            f"{campaign_cpu_hours(cfg):.3g} CPU-hours at {MS_PER_RUN:g} ms a run")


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
        both = set(signals.columns(m["outputs"])) & set(
            signals.columns(m["inputs"], m.get("exclude", ())))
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


def check_simulation(cfg: Mapping[str, Any], data: np.ndarray, n_valid: np.ndarray,
                     what: str) -> None:
    """Stop with the config keys that drive a simulation when its valid part is not finite.

    A defence behind :func:`validate`'s bound on ``ts``: whatever slips past it diverges with
    a message naming ``ts`` and the keys of the loop and the integrator, not a telemetry
    column.

    Parameters
    ----------
    cfg : mapping
        The configuration simulated.
    data : ndarray, shape (runs, samples, signals)
        Simulated telemetry (NaN after a run stops).
    n_valid : ndarray of int, shape (runs,)
    what : str
        What was simulated, for the message (e.g. ``"scenario 'ident'"``).

    Raises
    ------
    ConfigError
    """
    hit = first_offence(data, np.asarray(n_valid))
    if hit is None:
        return
    r, k, j = hit
    co = cfg["controller"]
    raise ConfigError(
        f"{what}: the simulation diverged ({signals.COLUMNS[j]} = {data[r, k, j]} at run {r}, "
        f"sample {k}); the config keys that drive it: 'ts' (value {cfg['ts']!r}), "
        f"'spacecraft.integrator.substeps' ({cfg['spacecraft']['integrator']['substeps']!r}), "
        f"'controller.bandwidth_rad_s' ({co['bandwidth_rad_s']!r}), 'controller.damping' "
        f"({co['damping']!r}), 'spacecraft.flexible.modes'"
    )


def config_hash(cfg: Mapping[str, Any]) -> str:
    """SHA-256 of the canonical JSON form of a config (first 16 hex digits)."""
    return hashlib.sha256(canonical(cfg).encode()).hexdigest()[:16]


def telemetry_metadata(cfg: Mapping[str, Any], scenario: str) -> dict[str, str]:
    """What the telemetry of ``scenario`` under this config says of itself: the metadata a
    stage checks the file it reads against (a swapped or stale file stops there)."""
    return {"scenario": scenario, "config_hash": config_hash(cfg)}


def canonical(cfg: Mapping[str, Any]) -> str:
    """Canonical JSON (sorted keys): equal configs give equal text."""
    return json.dumps(cfg, sort_keys=True, separators=(",", ":"))


def write_resolved(cfg: Mapping[str, Any], path: str | os.PathLike[str]) -> None:
    """Validate and write the merged config as JSON, atomically, and its validation stamp
    beside it (:func:`stamp_path`), so that :func:`load` does not validate it again."""
    validate(cfg)
    write_text(path, json.dumps(cfg, indent=1, sort_keys=True, allow_nan=False))
    write_text(stamp_path(path), validation_digest(cfg) + "\n")
