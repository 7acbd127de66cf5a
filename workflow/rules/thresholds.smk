# Stage 4: th and σ tuned on held-out tuning runs, validated on a second held-out set.


rule thresholds:
    input:
        cfg=RESOLVED,
        tune="results/data/tune.parquet",
        detectors=rules.design.output.detectors,
        banks=rules.design.output.banks,
    output:
        thresholds="results/tuning/thresholds.json",
        tradeoffs=expand(
            "results/tuning/{detector}_{kind}_tradeoff.tsv", detector=DETECTORS, kind=["sigma", "th"]
        ),
        plots=report(
            expand("results/tuning/{detector}_{kind}.png", detector=DETECTORS, kind=["sigma", "th"]),
            caption="../report/tradeoff.rst",
            category="Tuning",
        ),
    log:
        "results/logs/thresholds.log",
    benchmark:
        "results/benchmarks/thresholds.tsv"
    resources:
        mem_mb=6000,
        runtime=30,
    shell:
        "{MEXFDI} thresholds --config {input.cfg} --tune {input.tune}"
        " --detectors {input.detectors} --out-dir results/tuning 2> {log}"
