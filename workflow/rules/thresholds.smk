# Stage 4: th and σ tuned on held-out runs, validated on a second held-out set; one job per
# detector (they share only the fault-free plants), then one thresholds.json.


rule thresholds_detector:
    input:
        cfg=RESOLVED,
        tune="results/data/tune.parquet",
        detector="results/design/{detector}.json",
        bank="results/design/{detector}_bank.npz",
    output:
        part="results/tuning/{detector}_thresholds.json",
        tradeoffs=expand(
            "results/tuning/{{detector}}_{kind}_tradeoff.tsv", kind=["sigma", "th"]
        ),
        plots=report(
            expand("results/tuning/{{detector}}_{kind}.png", kind=["sigma", "th"]),
            caption="../report/tradeoff.rst",
            category="Tuning",
        ),
    log:
        "results/logs/thresholds_{detector}.log",
    benchmark:
        "results/benchmarks/thresholds_{detector}.tsv"
    wildcard_constraints:
        detector="|".join(DETECTORS),
    priority: 2
    conda:
        CONDA_ENV
    resources:
        mem_mb=6000,
        runtime=10,
    params:
        # The trade-off tables and plots, beside the part.
        out_dir=subpath(output.part, parent=True),
    shell:
        "python -m mexfdi thresholds --config {input.cfg} --tune {input.tune}"
        " --detectors {input.detector} --out-dir {params.out_dir} --out {output.part}"
        " 2> {log}"


rule thresholds:
    input:
        parts=expand("results/tuning/{detector}_thresholds.json", detector=DETECTORS),
    output:
        thresholds="results/tuning/thresholds.json",
    log:
        "results/logs/thresholds.log",
    benchmark:
        "results/benchmarks/thresholds.tsv"
    priority: 2
    conda:
        CONDA_ENV
    shell:
        "python -m mexfdi merge-thresholds --parts {input.parts}"
        " --out {output.thresholds} 2> {log}"
