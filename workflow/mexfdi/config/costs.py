"""What a study costs, checked at load: the telemetry one batch holds, the number of shards,
each job's memory against its rule's ``mem_mb`` (estimates fitted to measured peak RSS), and
the campaign's runs and CPU."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from mexfdi import signals
from mexfdi.errors import ConfigError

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
    size = int(c["shard_size"])
    count = (-(-int(c["runs"]) // size) * len(c["faults"]) * len(c["fault_times"])
             + -(-int(c["fault_free_runs"]) // size))
    if count > MAX_SHARDS:
        raise ConfigError(
            f"config key 'campaign.runs': value {c['runs']} with campaign.fault_free_runs "
            f"{c['fault_free_runs']} in shards of campaign.shard_size {c['shard_size']} makes "
            f"{count} shards (at most {MAX_SHARDS}; a larger shard_size)"
        )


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


#: Memory of the design job and of a detector's thresholds job (the rules' ``mem_mb`` in
#: workflow/rules/design.smk and thresholds.smk), MB.
DESIGN_MEM_MB = 4000
THRESHOLDS_MEM_MB = 6000

#: The design job: a base, and per sample of each run it holds at once (the runs of the
#: detector with the most faults, the ident and tune telemetry). Peak RSS of the default study
#: at design.runs 8 and 24, 520 and 964 MB, gives the slope (at 16 runs 727 MB: 3 % below).
_DESIGN_BASE_MB, _DESIGN_BYTES_PER_SAMPLE = 265.0, 700.0

#: A thresholds job: a base (the test study's), per sample of each fault-free and faulty run
#: it holds (default study at fault_free_runs 100 → 250 and tuning.runs 10 → 30: the larger
#: of the two detectors' slopes), and per sample and residual component of its fits (the gyro
#: job's rest). At or above every measured job (thruster 2916–4313 MB, gyro 3629–5699 MB).
_THRESHOLDS_BASE_MB = 290.0
_FREE_BYTES_PER_SAMPLE, _FAULTY_BYTES_PER_SAMPLE = 1380.0, 440.0
_FIT_BYTES_PER_SAMPLE_COMPONENT = 3200.0


def _design_runs(cfg: Mapping[str, Any]) -> tuple[int, str]:
    """Runs the design job holds at once, and the detector whose faults set them."""
    d = max(cfg["design"]["detectors"], key=lambda d: len(d["faults"]))
    sc = cfg["scenarios"]
    held = len(d["faults"]) * int(cfg["design"]["runs"])
    return held + int(sc["ident"].get("runs", 1)) + int(sc["tune"].get("runs", 1)), d["name"]


def design_memory_mb(cfg: Mapping[str, Any]) -> float:
    """Estimated peak memory of the design job, MB."""
    return (_DESIGN_BASE_MB
            + _design_runs(cfg)[0] * int(cfg["n_samples"]) * _DESIGN_BYTES_PER_SAMPLE / 1e6)


def residual_components(cfg: Mapping[str, Any], detector: Mapping[str, Any]) -> int:
    """Residual components of a detector's bank as the design builds it
    (:func:`mexfdi.stages.design.build_bank`): one per output (``full``, ``dos``), per output
    but one of each observer (``gos``), and one per redundancy pair, window and indicator."""
    model = {m["name"]: m for m in cfg["ident"]["models"]}[detector["model"]]
    outputs = detector.get("outputs") or model["outputs"]
    n = len(signals.expand([outputs] if isinstance(outputs, str) else list(outputs)))
    k = n * (n - 1) if detector["scheme"] == "gos" else n
    pairs = len(detector.get("redundancy") or [])
    windows = len(detector.get("redundancy_windows_s", [2.0])) if pairs else 0
    return k + pairs * windows * (1 + len(detector.get("redundancy_indicators", [])))


def _thresholds_runs(cfg: Mapping[str, Any], faults: int) -> tuple[int, int]:
    """Fault-free and faulty runs a thresholds job of a detector of ``faults`` faults holds:
    the held-out and the validation fault-free cells and a batch of the false-alarm
    calibration runs (``campaign.batch_runs`` at a time), and a cell of each of both per
    fault case (the detector's faults at every campaign fault time)."""
    t = cfg["tuning"]
    cases = faults * len(cfg["campaign"]["fault_times"])
    calibration = min(int(cfg["campaign"]["batch_runs"]),
                      int(t["false_alarm"]["calibration_runs"]))
    return (int(t["fault_free_runs"]) + int(t["validation_runs"]) + calibration,
            cases * (int(t["runs"]) + int(t["validation_runs"])))


def thresholds_memory_mb(cfg: Mapping[str, Any], detector: Mapping[str, Any]) -> float:
    """Estimated peak memory of the thresholds job of a detector (an entry of
    ``design.detectors``), MB."""
    free, faulty = _thresholds_runs(cfg, len(detector["faults"]))
    per_sample = (free * _FREE_BYTES_PER_SAMPLE + faulty * _FAULTY_BYTES_PER_SAMPLE
                  + residual_components(cfg, detector) * _FIT_BYTES_PER_SAMPLE_COMPONENT)
    return _THRESHOLDS_BASE_MB + int(cfg["n_samples"]) * per_sample / 1e6


def _check_job_memory(cfg: Mapping[str, Any]) -> None:
    """The design job and every thresholds job fit their rules' ``mem_mb``."""
    n = int(cfg["n_samples"])
    need = design_memory_mb(cfg)
    if need > DESIGN_MEM_MB:
        held, name = _design_runs(cfg)
        raise ConfigError(
            f"config key 'design.runs': value {cfg['design']['runs']} needs about "
            f"{need / 1e3:.1f} GB in the design job, more than its {DESIGN_MEM_MB} MB: it "
            f"holds {held} runs of n_samples {n} at once (design.runs for each of the faults "
            f"of detector {name!r} in design.detectors, and scenarios.ident.runs and "
            "scenarios.tune.runs)"
        )
    t = cfg["tuning"]
    for i, d in enumerate(cfg["design"]["detectors"]):
        need = thresholds_memory_mb(cfg, d)
        if need <= THRESHOLDS_MEM_MB:
            continue
        free, faulty = _thresholds_runs(cfg, len(d["faults"]))
        key = "fault_free_runs" if free >= faulty else "runs"
        cases = len(d["faults"]) * len(cfg["campaign"]["fault_times"])
        raise ConfigError(
            f"config key 'tuning.{key}': value {t[key]} needs about {need / 1e3:.1f} GB in the "
            f"thresholds job of detector {d['name']!r}, more than its {THRESHOLDS_MEM_MB} MB: "
            f"it holds {free} fault-free and {faulty} faulty runs of n_samples {n} at once "
            f"(tuning.fault_free_runs {t['fault_free_runs']} and tuning.validation_runs "
            f"{t['validation_runs']} fault-free; tuning.runs {t['runs']} and "
            f"tuning.validation_runs at each of its {cases} fault cases, "
            f"design.detectors.{i}.faults × campaign.fault_times) with "
            f"{residual_components(cfg, d)} residual components"
        )


#: CPU of one Monte-Carlo run, simulated and judged under every setting, ms
#: (``benchmarks/bench_campaign.py --jobs`` on the default study).
MS_PER_RUN = 15.0


def campaign_runs(cfg: Mapping[str, Any]) -> int:
    """Monte-Carlo runs of the campaign: every faulty cell's and the fault-free cell's."""
    c = cfg["campaign"]
    return int(c["runs"]) * len(c["faults"]) * len(c["fault_times"]) + int(c["fault_free_runs"])


def campaign_cpu_hours(cfg: Mapping[str, Any]) -> float:
    """The campaign's CPU at :data:`MS_PER_RUN`, hours."""
    return campaign_runs(cfg) * MS_PER_RUN / 3.6e6


def campaign_estimate(cfg: Mapping[str, Any]) -> str:
    """The campaign's size in a line: its runs and their CPU."""
    return (f"campaign: {campaign_runs(cfg)} Monte-Carlo runs, about "
            f"{campaign_cpu_hours(cfg):.3g} CPU-hours at {MS_PER_RUN:g} ms a run")
