# Config is validated once, when the workflow loads: first against config/schema.yaml with
# Snakemake's validator, then the physical checks of mexfdi.config (positive-definite inertia,
# fault times inside the horizon, ...), which name the offending key and value.
import json

from mexfdi import config as mexfdi_config

validate(config, str(Path(workflow.basedir) / "config" / "schema.yaml"))
mexfdi_config.validate(config)

RESOLVED = "results/config.json"
MEXFDI = "python -m mexfdi"


rule resolved_config:
    """The merged, validated config every stage reads; rewritten when the config changes."""
    output:
        RESOLVED,
    params:
        text=mexfdi_config.canonical(config),
    log:
        "results/logs/config.log",
    run:
        mexfdi_config.write_resolved(json.loads(params.text), output[0])
