# Stage 6: Rerun recordings of run 0 of every fault case (and a fault-free run), with the
# residuals against their tuned σ band, and a PNG of each detector's residual traces.
RECORDING_CASES = ["FaultFree", *config["campaign"]["faults"]]


rule recordings:
    input:
        cfg=RESOLVED,
        thresholds=rules.thresholds.output.thresholds,
        detectors=rules.design.output.detectors,
        banks=rules.design.output.banks,
    output:
        rrd=expand("results/rerun/{case}.rrd", case=RECORDING_CASES),
        plots=report(
            expand("results/rerun/{detector}_residuals.png", detector=DETECTORS),
            caption="../report/residuals.rst",
            category="Residual traces",
        ),
    log:
        "results/logs/recordings.log",
    benchmark:
        "results/benchmarks/recordings.tsv"
    # Below the campaign's jobs: it fills a free core instead of delaying one of them.
    priority: FILL_PRIORITY
    conda:
        CONDA_ENV
    resources:
        mem_mb=3000,
        runtime=15,
    params:
        out_dir=subpath(lambda wildcards, output: output.rrd[0], parent=True),
    shell:
        "python -m mexfdi recordings --config {input.cfg} --thresholds {input.thresholds}"
        " --detectors {input.detectors} --out-dir {params.out_dir} 2> {log}"
