# On demand: the study's detectors, under their headline settings and thresholds, over the
# user's telemetry logs, e.g.
#   snakemake -c all detect --config detect=examples/flight.mcap
# One job per log, its results in results/detect/{name}/ (name: the file's stem).
from mexfdi.files.telemetry_sources import matching

# Checked as part of the config would be, key and value named (the study's keys already are).
if DETECT:
    mexfdi_config.validate({**config, "detect": DETECT})

# The logs of detect.telemetry (a path or glob, or a list of them) by stem.
DETECT_LOGS = {
    p.stem: str(p) for p in matching(DETECT.get("telemetry", []), "detect.telemetry")
}
DETECT_FAIL = str(DETECT.get("fail_on_alarm", False)).lower() == "true"


rule detect_log:
    input:
        cfg=RESOLVED,
        thresholds=rules.thresholds.output.thresholds,
        detectors=rules.design.output.detectors,
        banks=rules.design.output.banks,
        telemetry=lambda w: DETECT_LOGS[w.name],
    output:
        events="results/detect/{name}/events.tsv",
        summary="results/detect/{name}/summary.md",
        rrd="results/detect/{name}/recording.rrd",
    log:
        "results/logs/detect/{name}.log",
    benchmark:
        "results/benchmarks/detect/{name}.tsv"
    wildcard_constraints:
        name="|".join(DETECT_LOGS) or "(?!)",
    conda:
        CONDA_ENV
    resources:
        mem_mb=2000,
        runtime=10,
    params:
        out_dir=subpath(output.events, ancestor=2),
        fail="--fail-on-alarm" if DETECT_FAIL else "",
    shell:
        "python -m mexfdi detect --config {input.cfg} --thresholds {input.thresholds}"
        " --detectors {input.detectors} --telemetry {input.telemetry}"
        " --out-dir {params.out_dir} {params.fail} 2> {log}"


rule detect:
    """Every log of detect.telemetry judged (nothing without it)."""
    input:
        expand("results/detect/{name}/events.tsv", name=DETECT_LOGS),
