"""Command line: one subcommand per pipeline stage. The Snakemake rules call these.

This is the only module that reads or writes files named on the command line; it turns the
library's typed errors into a one-line message and a non-zero exit status.
"""

from __future__ import annotations

import argparse
import logging
import sys
import time
from collections.abc import Sequence

from mexfdi import __version__
from mexfdi import config as cfgmod
from mexfdi.spacecraft.faults import FaultError
from mexfdi.telemetry import TelemetryError

log = logging.getLogger("mexfdi")

#: Errors that mean "bad input", reported without a traceback.
_INPUT_ERRORS: tuple[type[Exception], ...] = (cfgmod.ConfigError, FaultError, TelemetryError)


def _config(args: argparse.Namespace) -> dict:
    return cfgmod.load(*args.config)


def cmd_config(args: argparse.Namespace) -> None:
    """Validate and merge config files; write the resolved config as JSON."""
    cfg = _config(args)
    cfgmod.write_resolved(cfg, args.out)
    log.info("config %s valid, written to %s", cfgmod.config_hash(cfg), args.out)


def cmd_datasets(args: argparse.Namespace) -> None:
    """Simulate one scenario and write its telemetry (Parquet and/or MCAP)."""
    from mexfdi.datasets import simulate_scenario, write_all

    cfg = _config(args)
    if args.scenario not in cfg["scenarios"]:
        raise cfgmod.ConfigError(
            f"config key 'scenarios.{args.scenario}' is missing "
            f"(known: {', '.join(cfg['scenarios'])})"
        )
    t0 = time.perf_counter()
    tel = simulate_scenario(cfg, args.scenario)
    log.info(
        "simulated %s: %d run(s) × %d samples in %.2f s; criteria %s",
        args.scenario,
        tel.runs,
        tel.samples,
        time.perf_counter() - t0,
        tel.metadata["criterion"],
    )
    write_all(tel, args.out)
    log.info("wrote %s", ", ".join(args.out))


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="mexfdi",
        description="Identification-based FDI for a Mars Express-like attitude control system.",
    )
    p.add_argument("--version", action="version", version=f"mexfdi {__version__}")
    p.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    sub = p.add_subparsers(dest="command", required=True, metavar="STAGE")

    def add(name: str, func, help_: str) -> argparse.ArgumentParser:
        sp = sub.add_parser(name, help=help_, description=func.__doc__)
        sp.add_argument(
            "--config",
            nargs="+",
            required=True,
            metavar="FILE",
            help="config files (YAML or JSON), later ones override earlier ones",
        )
        sp.set_defaults(func=func)
        return sp

    sp = add("config", cmd_config, "validate and resolve the configuration")
    sp.add_argument("--out", required=True, help="resolved config JSON")
    sp = add("datasets", cmd_datasets, "simulate a scenario's telemetry dataset")
    sp.add_argument("--scenario", required=True, help="scenario key, e.g. ident, valid, tune")
    sp.add_argument("--out", nargs="+", required=True, help="output files (.parquet, .mcap)")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.INFO,
        format="%(asctime)s %(name)s %(levelname)s %(message)s",
        stream=sys.stderr,
    )
    try:
        args.func(args)
    except _INPUT_ERRORS as exc:
        print(f"mexfdi {args.command}: error: {exc}", file=sys.stderr)
        return 2
    return 0
