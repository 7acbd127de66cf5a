"""mexfdi: identification-based fault detection and isolation for a Mars Express-like
attitude control system.

Modules, one per concept (see ``docs/architecture.md``):

- :mod:`mexfdi.spacecraft` -- nonlinear plant, thrusters, sensors, controller, faults, scenarios
- :mod:`mexfdi.signals` -- the signal catalogue (names, units, groups)
- :mod:`mexfdi.telemetry` -- the in-memory telemetry batch
- :mod:`mexfdi.files.telemetry` -- its Parquet and MCAP files
- :mod:`mexfdi.files.telemetry_checks` -- telemetry checked against the pipeline's config
- :mod:`mexfdi.ident` -- ARX, EIV, N4SID, PEM, metrics, order sweep
- :mod:`mexfdi.config` -- loading and validating the study configuration
- :mod:`mexfdi.cli` -- one subcommand per pipeline stage
"""

__version__ = "0.1.0"
