# mexfdi: identification-based FDI for a Mars Express-like attitude control system.
# The workflow is a set of includes, one per stage; all logic lives in workflow/mexfdi.
from pathlib import Path

from snakemake.utils import min_version, validate

min_version("9.0")


configfile: str(Path(workflow.basedir) / "config" / "config.yaml")


report: "workflow/report/workflow.rst"


# The logs the detect target judges are not part of the study: kept out of the resolved
# config, so a detection never reruns the study (workflow/rules/detect.smk reads them).
DETECT = config.pop("detect", None) or {}
# A bare path or glob (--config detect=FILE) is the logs alone.
if isinstance(DETECT, str):
    DETECT = {"telemetry": DETECT}


include: "workflow/rules/common.smk"
include: "workflow/rules/datasets.smk"
include: "workflow/rules/models.smk"
include: "workflow/rules/design.smk"
include: "workflow/rules/thresholds.smk"
include: "workflow/rules/campaign.smk"
include: "workflow/rules/recordings.smk"
include: "workflow/rules/replication.smk"
include: "workflow/rules/robustness.smk"
include: "workflow/rules/detect.smk"


rule all:
    default_target: True
    input:
        rules.datasets.input,
        rules.models.input,
        rules.design.output,
        rules.thresholds.output,
        rules.tables.output,
        rules.recordings.output,
        rules.notable_recordings.output,
        rules.provenance.output,
