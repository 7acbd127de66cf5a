# Stage 1: telemetry datasets from the simulator (identification, validation, tuning).
SCENARIOS = ["ident", "valid", "tune"]


rule dataset:
    input:
        RESOLVED,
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
        "python -m mexfdi datasets --config {input} --scenario {wildcards.scenario}"
        " --out {output.parquet} {output.mcap} 2> {log}"


rule datasets:
    input:
        expand(
            "results/data/{scenario}.{ext}",
            scenario=SCENARIOS,
            ext=["parquet", "mcap"],
        ),
