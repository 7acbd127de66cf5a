# Stage 1: telemetry datasets (identification, validation, tuning), simulated or read from the
# user's files (datasets.source: files; mexfdi.files.telemetry_logs checks every row of them).
from mexfdi.files.telemetry_sources import dataset_files

SCENARIOS = ["ident", "valid", "tune"]


rule dataset:
    input:
        # Not from the function: the paths an input function returns are not formatted with
        # the wildcards of a replica's prefix (replication.smk).
        cfg=RESOLVED,
        # The user's files of the dataset where the study reads files: a changed one reruns it.
        files=lambda w: [str(p) for p in dataset_files(config, w.scenario)],
    output:
        parquet="results/data/{scenario}.parquet",
        mcap="results/data/{scenario}.mcap",
    log:
        "results/logs/datasets/{scenario}.log",
    benchmark:
        "results/benchmarks/datasets/{scenario}.tsv"
    wildcard_constraints:
        scenario="|".join(SCENARIOS),
    conda:
        CONDA_ENV
    resources:
        mem_mb=mexfdi_config.DATASETS_MEM_MB,
        runtime=10,
    shell:
        "python -m mexfdi datasets --config {input.cfg} --scenario {wildcards.scenario}"
        " --out {output.parquet} {output.mcap} 2> {log}"


rule datasets:
    input:
        expand(
            "results/data/{scenario}.{ext}",
            scenario=SCENARIOS,
            ext=["parquet", "mcap"],
        ),
