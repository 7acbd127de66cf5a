# Stage 8: the headline detectors as tuned, on the campaign's runs with the plant's
# uncertainty scaled (target robustness, not part of all): a job per scale, then the table.
import re

from mexfdi.config import robustness as mexfdi_robustness

ROBUSTNESS = mexfdi_robustness.spec(config)
SCALES = [mexfdi_robustness.scale_name(s) for s in ROBUSTNESS["scales"]]


rule robustness_scale:
    input:
        cfg=RESOLVED,
        thresholds="results/tuning/thresholds.json",
        detectors=rules.design.output.detectors,
        banks=rules.design.output.banks,
    output:
        "results/robustness/scale{scale}.parquet",
    log:
        "results/logs/robustness/scale{scale}.log",
    benchmark:
        "results/benchmarks/robustness/scale{scale}.tsv"
    wildcard_constraints:
        scale="|".join(re.escape(s) for s in SCALES),
    conda:
        CONDA_ENV
    resources:
        mem_mb=3000,
        runtime=30,
    shell:
        "python -m mexfdi robustness-scale --config {input.cfg} --scale {wildcards.scale}"
        " --thresholds {input.thresholds} --detectors {input.detectors} --out {output}"
        " 2> {log}"


rule robustness:
    input:
        cfg=RESOLVED,
        outcomes=expand("results/robustness/scale{scale}.parquet", scale=SCALES),
    output:
        tsv="results/tables/robustness.tsv",
        md=report(
            "results/tables/robustness.md",
            caption="../report/robustness.rst",
            category="Tables",
            subcategory="Robustness",
        ),
    log:
        "results/logs/robustness.log",
    benchmark:
        "results/benchmarks/robustness.tsv"
    conda:
        CONDA_ENV
    resources:
        mem_mb=1000,
        runtime=5,
    params:
        scales=SCALES,
        out_dir=subpath(output.tsv, parent=True),
    shell:
        "python -m mexfdi robustness --config {input.cfg} --scales {params.scales}"
        " --outcomes {input.outcomes} --out-dir {params.out_dir} 2> {log}"
