"""Command line: one subcommand per pipeline stage. The Snakemake rules call these.

Each subcommand parses its arguments and calls the library function that owns the stage
(which reads and writes the files named); this module turns the library's typed errors into a
one-line message and a non-zero exit status. A stage's modules are imported when it runs, so
that a job pays only for the libraries its stage needs.
"""

from __future__ import annotations

import argparse
import logging
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from mexfdi import __version__, errors, lineage

if TYPE_CHECKING:
    from mexfdi.config import Study

log = logging.getLogger("mexfdi")

#: Errors that mean "bad input", reported without a traceback: every typed error of the
#: project (:mod:`mexfdi.errors`, which imports nothing, so no stage loads to catch them).
_INPUT_ERRORS: tuple[type[Exception], ...] = tuple(getattr(errors, n) for n in errors.__all__)


def _study(args: argparse.Namespace) -> Study:
    """The job's study, built once from its ``--config`` files."""
    from mexfdi import config

    return config.study(*args.config)


def cmd_config(args: argparse.Namespace) -> None:
    """Validate and merge config files; write the resolved config as JSON."""
    from mexfdi import config

    cfg = config.load(*args.config)
    config.write_resolved(cfg, args.out)
    log.info("config %s valid, written to %s", config.config_hash(cfg), args.out)


def cmd_datasets(args: argparse.Namespace) -> None:
    """Simulate one scenario and write its telemetry (Parquet and/or MCAP)."""
    from mexfdi.stages.datasets import write_scenario

    t0 = time.perf_counter()
    tel = write_scenario(_study(args), args.scenario, args.out)
    log.info("%s: %d run(s) × %d samples in %.2f s; criteria %s → %s", args.scenario, tel.runs,
             tel.samples, time.perf_counter() - t0, tel.metadata["criterion"], ", ".join(args.out))


def cmd_models(args: argparse.Namespace) -> None:
    """Order sweep of one model set: fit, score, select; write the sweep, plots and model."""
    from mexfdi.stages.models import fit_model_set

    fit_model_set(_study(args), args.model, args.ident, args.valid, args.sweep, args.vaf_plot,
                  args.sv_plot, args.out)


def cmd_vaf_table(args: argparse.Namespace) -> None:
    """Merge the per-model sweeps into order_sweep.tsv and the lecture-style vaf_table.tsv."""
    from mexfdi.stages.models import merge_sweeps

    merge_sweeps(args.sweeps, args.order_sweep, args.vaf_table)


def cmd_design(args: argparse.Namespace) -> None:
    """Residual banks, fault signatures and residual-set choice of every detector."""
    from mexfdi.stages.design import write_design

    write_design(_study(args), args.ident, args.tune, args.models, args.lecture,
                 Path(args.out_dir))


def cmd_thresholds(args: argparse.Namespace) -> None:
    """Tune th and σ of every detector on held-out tuning runs; validate on a second set."""
    from pathlib import Path

    from mexfdi.detection.detector import load_configured
    from mexfdi.files import telemetry as telemetry_files
    from mexfdi.files.thresholds import write_thresholds
    from mexfdi.stages.thresholds import thresholds_stage

    study = _study(args)
    tune = telemetry_files.read(args.tune, ts=study.ts, n_samples=study.n_samples,
                                expect=study.telemetry_metadata("tune"))
    detectors = [load_configured(study.cfg, p) for p in args.detectors]
    doc = thresholds_stage(study, tune, detectors, Path(args.out_dir))
    write_thresholds(args.out or Path(args.out_dir) / "thresholds.json",
                     {d: t.entry() for d, t in doc.items()})


def cmd_merge_thresholds(args: argparse.Namespace) -> None:
    """One thresholds.json from per-detector ones (the thresholds stage runs a job per
    detector)."""
    from mexfdi.files.thresholds import merge_thresholds, write_thresholds

    write_thresholds(args.out, merge_thresholds(args.parts))


def cmd_campaign_shard(args: argparse.Namespace) -> None:
    """Monte-Carlo shards: simulate, generate residuals, judge every setting; a Parquet file
    per shard."""
    from mexfdi.stages.campaign import shard_stage

    shard_stage(_study(args), args.shard, args.detectors, args.thresholds, args.out,
                args.timing, args.resume_dir)


def cmd_tables(args: argparse.Namespace) -> None:
    """The lecture's tables (TSV, Markdown, LaTeX) and ours beside the lecture's."""
    from mexfdi.stages.tables import write_tables

    write_tables(_study(args), args.outcomes, args.timing, args.thresholds,
                 Path(args.out_dir), Path(args.timing_dir))


def cmd_replication_unseen(args: argparse.Namespace) -> None:
    """Every replica's headline detectors judged on fault-free plants of a stream no replica
    drew."""
    from mexfdi.stages.replication import load_replicas, unseen_stage

    study = _study(args)
    first, stop = args.runs
    unseen_stage(study, load_replicas(study, args.seeds, args.thresholds, args.detectors),
                 range(first, stop), args.out)


def cmd_replication(args: argparse.Namespace) -> None:
    """The replication table: every replica's headline rates side by side, with the unseen
    plants' false alarms."""
    from mexfdi.stages.replication import replication_stage

    replication_stage(args.seeds, args.headline, args.unseen, args.unseen_runs,
                      Path(args.out_dir))


def cmd_robustness_scale(args: argparse.Namespace) -> None:
    """The headline detectors, as tuned, on the campaign's runs with the plant's uncertainty
    scaled."""
    from mexfdi.stages.robustness import scale_stage

    scale_stage(_study(args), args.scale, args.detectors, args.thresholds, args.out)


def cmd_robustness(args: argparse.Namespace) -> None:
    """The robustness table: the headline rates at every scale of the plant's uncertainty."""
    from mexfdi.stages.robustness import robustness_stage

    robustness_stage(_study(args), args.scales, args.outcomes, Path(args.out_dir))


def _run_range(text: str) -> tuple[int, int]:
    """``FIRST:STOP`` → the two run indices (argparse type)."""
    try:
        first, stop = (int(x) for x in text.split(":"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected FIRST:STOP run indices") from None
    if not 0 <= first < stop:
        raise argparse.ArgumentTypeError(f"{text!r}: expected 0 <= FIRST < STOP")
    return first, stop


def cmd_calibration(args: argparse.Namespace) -> None:
    """Time to failure per fault case and time on held-out plants, and how many of the
    lecture's cells the plant reproduces (re-measure it whenever the plant changes)."""
    from mexfdi.stages.tables import calibration_report

    sys.stdout.write(calibration_report(_study(args), args.runs, args.stream))


def cmd_recordings(args: argparse.Namespace) -> None:
    """Rerun recordings (.rrd) of run 0 of every fault case and a fault-free run, judged under
    each detector's headline setting, and a PNG of each detector's residuals with a band."""
    from mexfdi.stages.recordings import write_recordings

    write_recordings(_study(args), args.detectors, args.thresholds, args.band,
                     Path(args.out_dir))


def cmd_recording_run(args: argparse.Namespace) -> None:
    """A Rerun recording of any one campaign run, {fault_case}_{fault_time}_run{k}, judged
    under each detector's headline setting: the campaign's outcome for that run."""
    from mexfdi.stages.recordings import write_run

    write_run(_study(args), args.detectors, args.thresholds, args.run, Path(args.out),
              args.band)


def cmd_notable_recordings(args: argparse.Namespace) -> None:
    """Rerun recordings of every campaign run the headline settings got wrong (false alarms,
    misses, wrong isolations) and their index notable.md."""
    from mexfdi.stages.recordings import write_notable

    write_notable(_study(args), args.detectors, args.thresholds, args.outcomes,
                  Path(args.out_dir), args.band)


def cmd_detect(args: argparse.Namespace) -> int:
    """Run the study's detectors (headline settings and thresholds) over telemetry logs:
    per log, results/detect/{name}/events.tsv, summary.md and recording.rrd. With
    --fail-on-alarm the exit status is 1 when anything alarmed."""
    from mexfdi.stages.detect import detect_stage

    study = _study(args)
    columns = (study.cfg.get("detect") or {}).get("columns")
    alarms = detect_stage(study, args.detectors, args.thresholds, args.telemetry,
                          Path(args.out_dir), columns, args.fault, args.onset)
    return 1 if args.fail_on_alarm and alarms else 0


def cmd_provenance(args: argparse.Namespace) -> None:
    """Record what computed the study: code, config, interpreter, packages, CPU, and the
    kernels numpy's and scipy's OpenBLAS, numpy and numba use in this process."""
    from mexfdi.stages import provenance

    record = provenance.collect(args.config, args.root)
    provenance.write(args.out, record)
    log.info("provenance written to %s (numerics pinned: %s)", args.out,
             record["numerics"]["pinned"])


def cmd_checksums(args: argparse.Namespace) -> int:
    """Check the reproducible files of a results folder against a checksum manifest (exit
    status 1 unless every file is the same), or write the manifest with --write."""
    from mexfdi.files import checksums

    if args.write:
        n = checksums.write_manifest(args.results, args.manifest)
        log.info("%d checksums of %s written to %s", n, args.results, args.manifest)
        return 0
    report = checksums.check(args.results, args.manifest)
    for e in report.entries:
        print(f"{e.status:<8} {e.path}")
    c = {s: report.count(s) for s in checksums.STATUSES}
    print(f"{c['same']} same, {c['differs']} differ, {c['missing']} missing, "
          f"{c['unexpected']} unexpected")
    return 0 if report.ok else 1


def cmd_summary(args: argparse.Namespace) -> int:
    """The headline figures of a study as the README's block: printed, written into a file
    (--write) or checked against it (--check: exit status 1 when it differs)."""
    from mexfdi.stages import summary

    found = summary.read(args.tables, args.thresholds)
    block = summary.render(found)
    if args.write:
        from mexfdi.fileio import write_text

        path = Path(args.write)
        write_text(path, summary.replace_block(path.read_text(encoding="utf-8"), block, str(path)))
        return 0
    if args.check:
        if summary.check(args.check, found):
            return 0
        log.error("%s: the headline figures differ from %s; rewrite them with --write",
                  args.check, args.tables)
        return 1
    print(block)
    return 0


def _a(*flags: str, **kw: Any) -> tuple[tuple[str, ...], dict[str, Any]]:
    """One argument of a subcommand: ``add_argument``'s flags and keywords."""
    return flags, kw


_REQ = {"required": True}
_MANY = {"nargs": "+", "required": True}
#: Marks an argument naming files the stage reads: each is checked against its lineage
#: record before the stage runs (:mod:`mexfdi.lineage`).
_IN = {"_input": True}
_DETECTORS = _a("--detectors", **_MANY, **_IN, help="design/*.json")
_THRESHOLDS = _a("--thresholds", **_REQ, **_IN, help="tuning/thresholds.json")
_BAND = _a("--band", default="tuned_sigma",
           help="the band drawn on the residual tabs (tuned_sigma)")
#: Subcommands that write no pipeline results, so no lineage records.
_UNRECORDED = frozenset({"calibration", "checksums", "summary"})

#: Every subcommand: name, function, help, whether it takes ``--config FILE...``, its
#: arguments, and a group of mutually exclusive ones.
_COMMANDS: tuple[tuple[str, Callable[..., Any], str, bool, tuple, tuple], ...] = (
    ("config", cmd_config, "validate and resolve the configuration", True,
     (_a("--out", **_REQ, help="resolved config JSON"),), ()),
    ("datasets", cmd_datasets, "simulate a scenario's telemetry dataset", True,
     (_a("--scenario", **_REQ, help="scenario key, e.g. ident, valid, tune"),
      _a("--out", **_MANY, help="output files (.parquet, .mcap)")), ()),
    ("models", cmd_models, "order sweep and selection of one model set", True,
     (_a("--model", **_REQ, help="name of the model set in ident.models"),
      _a("--ident", **_REQ, **_IN, help="identification telemetry"),
      _a("--valid", **_REQ, **_IN, help="validation telemetry"),
      _a("--sweep", **_REQ, help="order-sweep TSV of this model set"),
      _a("--vaf-plot", **_REQ, help="VAF against order, PNG"),
      _a("--sv-plot", **_REQ, help="singular values, PNG"),
      _a("--out", **_REQ, help="selected model, .npz")), ()),
    ("vaf-table", cmd_vaf_table, "merge the sweeps into the lecture-style tables", False,
     (_a("--sweeps", **_MANY, **_IN, help="per-model sweep TSVs"),
      _a("--order-sweep", **_REQ, help="all orders of all model sets, TSV"),
      _a("--vaf-table", **_REQ, help="the selected models, lecture's columns")), ()),
    ("design", cmd_design, "residual banks, signatures and isolability", True,
     (_a("--ident", **_REQ, **_IN, help="identification telemetry"),
      _a("--tune", **_REQ, **_IN, help="fault-free tuning telemetry"),
      _a("--models", **_MANY, **_IN, help="selected models (.npz)"),
      _a("--lecture", help="folder of the lecture's tables (optional)"),
      _a("--out-dir", **_REQ, help="results/design")), ()),
    ("thresholds", cmd_thresholds, "tune th and σ on held-out tuning runs", True,
     (_a("--tune", **_REQ, **_IN, help="fault-free tuning telemetry (the bands)"), _DETECTORS,
      _a("--out-dir", **_REQ, help="results/tuning (trade-off tables, plots)"),
      _a("--out", help="thresholds JSON (default OUT_DIR/thresholds.json)")), ()),
    ("merge-thresholds", cmd_merge_thresholds, "one thresholds.json from per-detector ones",
     False, (_a("--parts", **_MANY, **_IN, help="per-detector thresholds JSON"),
             _a("--out", **_REQ, help="tuning/thresholds.json")), ()),
    ("campaign-shard", cmd_campaign_shard, "Monte-Carlo shards, a file each", True,
     (_a("--shard", **_MANY, help="shard ids, e.g. Thruster2Open_100_0"), _THRESHOLDS,
      _DETECTORS, _a("--out", **_MANY, help="outcomes Parquet, one per shard in the same order"),
      _a("--timing", **_MANY, help="timing Parquet (process and wall times), one per shard in "
         "the same order"),
      _a("--resume-dir", help="keep finished batches here until the job ends, and take them "
         "from here on a rerun of an interrupted job")), ()),
    ("tables", cmd_tables, "the lecture's tables from the campaign outcomes", True,
     (_a("--outcomes", **_MANY, **_IN, help="campaign shard Parquet files"), _THRESHOLDS,
      _a("--timing", **_MANY, **_IN, help="campaign timing Parquet files"),
      _a("--out-dir", **_REQ, help="results/tables"),
      _a("--timing-dir", **_REQ, help="results/timing (the CPU-time table: measured, not "
         "reproduced)")), ()),
    ("replication-unseen", cmd_replication_unseen,
     "every replica's detectors on fault-free plants no replica drew", True,
     (_a("--seeds", type=int, **_MANY, help="the replicas' root seeds"),
      _a("--thresholds", **_MANY, **_IN, help="each replica's tuning/thresholds.json, in the "
         "seeds' order"), _DETECTORS,
      _a("--runs", type=_run_range, **_REQ, help="FIRST:STOP runs of the unseen stream"),
      _a("--out", **_REQ, help="unseen-stream outcomes, Parquet")), ()),
    ("replication", cmd_replication, "the replication table", False,
     (_a("--seeds", type=int, **_MANY, help="the replicas' root seeds"),
      _a("--headline", **_MANY, **_IN, help="every replica's tables/{detector}_headline.tsv"),
      _a("--unseen", **_MANY, **_IN, help="unseen-stream outcome files"),
      _a("--unseen-runs", type=int, **_REQ, help="unseen plants each detector was judged on"),
      _a("--out-dir", **_REQ, help="results/tables")), ()),
    ("robustness-scale", cmd_robustness_scale,
     "the headline detectors on plants with scaled uncertainty", True,
     (_a("--scale", type=float, **_REQ, help="multiplier of the plant's uncertainty"),
      _THRESHOLDS, _DETECTORS, _a("--out", **_REQ, help="outcomes Parquet")), ()),
    ("robustness", cmd_robustness, "the robustness table", True,
     (_a("--scales", type=float, **_MANY, help="the scales, in the order of --outcomes"),
      _a("--outcomes", **_MANY, **_IN, help="one robustness-scale file per scale"),
      _a("--out-dir", **_REQ, help="results/tables")), ()),
    ("calibration", cmd_calibration, "failure pattern of the plant against the lecture", True,
     (_a("--runs", type=int, default=20, help="runs per cell (20)"),
      _a("--stream", default="calibration",
         help="seed stream of the plants (calibration; not the campaign's)")), ()),
    ("recordings", cmd_recordings, "Rerun recordings of run 0 of every fault case", True,
     (_THRESHOLDS, _DETECTORS, _BAND, _a("--out-dir", **_REQ, help="results/rerun")), ()),
    ("recording-run", cmd_recording_run, "a Rerun recording of any one campaign run", True,
     (_THRESHOLDS, _DETECTORS, _BAND,
      _a("--run", **_REQ, help="{fault_case}_{fault_time}_run{k}, e.g. Thruster2Open_100_run3"),
      _a("--out", **_REQ, help="results/rerun/RUN.rrd")), ()),
    ("notable-recordings", cmd_notable_recordings,
     "Rerun recordings of the campaign runs the headline settings got wrong", True,
     (_THRESHOLDS, _DETECTORS, _BAND,
      _a("--outcomes", **_MANY, **_IN, help="campaign shard Parquet files"),
      _a("--out-dir", **_REQ, help="results/rerun/notable")), ()),
    ("detect", cmd_detect, "run the study's detectors over telemetry logs", True,
     (_THRESHOLDS, _DETECTORS,
      _a("--telemetry", **_MANY, **_IN, help="logs (.parquet, .mcap; docs/telemetry.md)"),
      _a("--out-dir", **_REQ, help="results/detect (a folder per log, by its stem)"),
      _a("--fault", help="the injected fault, if known (with --onset): the campaign's times"),
      _a("--onset", type=float, help="its onset, s"),
      _a("--fail-on-alarm", action="store_true",
         help="exit status 1 when any detector alarmed on any log")), ()),
    ("provenance", cmd_provenance, "record what computed the study", False,
     (_a("--config", **_REQ, **_IN, help="the resolved config, results/config.json"),
      _a("--out", **_REQ, help="results/provenance.json"),
      _a("--root", default=".", help="the project's git checkout (.)")), ()),
    ("checksums", cmd_checksums, "check the results against a checksum manifest", False,
     (_a("--results", **_REQ, help="the results folder"),
      _a("--manifest", **_REQ, help="sha256sum manifest, e.g. config/default.sha256"),
      _a("--write", action="store_true",
         help="write the manifest from the results instead of checking")), ()),
    ("summary", cmd_summary, "the headline figures of a study (the README's)", False,
     (_a("--tables", **_REQ, help="results/tables"),
      _a("--thresholds", **_REQ, **_IN, help="results/tuning/thresholds.json")),
     (_a("--write", metavar="FILE", help="replace FILE's headline block"),
      _a("--check", metavar="FILE", help="exit 1 unless FILE's block is current"))),
)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="mexfdi",
        description="Identification-based FDI for a Mars Express-like attitude control system.",
    )
    p.add_argument("--version", action="version", version=f"mexfdi {__version__}")
    p.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    sub = p.add_subparsers(dest="command", required=True, metavar="STAGE")
    for name, func, help_, configs, args, exclusive in _COMMANDS:
        sp = sub.add_parser(name, help=help_, description=func.__doc__)
        inputs = ["config"] if configs else []
        if configs:
            sp.add_argument("--config", nargs="+", required=True, metavar="FILE",
                            help="config files (YAML or JSON), later ones override earlier ones")
        for flags, kw in args:
            kw = dict(kw)
            if kw.pop("_input", False):
                inputs.append(flags[0].lstrip("-").replace("-", "_"))
            sp.add_argument(*flags, **kw)
        sp.set_defaults(func=func, inputs=tuple(inputs))
        group = sp.add_mutually_exclusive_group() if exclusive else None
        for flags, kw in exclusive:
            group.add_argument(*flags, **kw)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.INFO,
        format="%(asctime)s %(name)s %(levelname)s %(message)s",
        stream=sys.stderr,
    )
    lineage.discard()
    try:
        for name in args.inputs:
            value = getattr(args, name)
            for path in value if isinstance(value, list) else [value]:
                lineage.check(path)
        # A stage may return an exit status (checksums: 1 when a file differs).
        status = args.func(args)
        if args.command not in _UNRECORDED:
            lineage.write_records(args.command)
    except _INPUT_ERRORS as exc:
        print(f"mexfdi {args.command}: error: {exc}", file=sys.stderr)
        return 2
    finally:
        lineage.discard()
    return status or 0
