# Stage 6: Rerun recordings judged under each detector's headline setting: run 0 of every
# fault case (and a fault-free run) with a PNG of each detector's residual traces, any
# campaign run on demand, and every run the headline settings got wrong in the campaign.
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
        mem_mb=1000,
        runtime=5,
    params:
        out_dir=subpath(lambda wildcards, output: output.rrd[0], parent=True),
    shell:
        "python -m mexfdi recordings --config {input.cfg} --thresholds {input.thresholds}"
        " --detectors {input.detectors} --out-dir {params.out_dir} 2> {log}"


rule recording_run:
    """Any campaign run on demand, e.g. results/rerun/Thruster2Open_100_run3.rrd: the
    campaign's plant, noise and outcome for that run, from the config, seed and thresholds.
    """
    input:
        cfg=RESOLVED,
        thresholds=rules.thresholds.output.thresholds,
        detectors=rules.design.output.detectors,
        banks=rules.design.output.banks,
    output:
        "results/rerun/{fault_case}_{fault_time}_run{k}.rrd",
    log:
        "results/logs/rerun/{fault_case}_{fault_time}_run{k}.log",
    benchmark:
        "results/benchmarks/rerun/{fault_case}_{fault_time}_run{k}.tsv"
    wildcard_constraints:
        fault_case="[A-Za-z0-9]+",
        fault_time="[0-9.e+-]+",
        k="[0-9]+",
    conda:
        CONDA_ENV
    resources:
        mem_mb=2000,
        runtime=5,
    params:
        run="{fault_case}_{fault_time}_run{k}",
    shell:
        "python -m mexfdi recording-run --config {input.cfg} --thresholds {input.thresholds}"
        " --detectors {input.detectors} --run {params.run} --out {output} 2> {log}"


rule notable_recordings:
    """Every campaign run the headline settings got wrong (false alarms, misses, wrong
    isolations), recorded, and their index notable.md."""
    input:
        cfg=RESOLVED,
        thresholds=rules.thresholds.output.thresholds,
        detectors=rules.design.output.detectors,
        banks=rules.design.output.banks,
        outcomes=expand("results/campaign/{shard}.parquet", shard=SHARDS),
    output:
        directory("results/rerun/notable"),
    log:
        "results/logs/notable_recordings.log",
    benchmark:
        "results/benchmarks/notable_recordings.tsv"
    priority: FILL_PRIORITY
    conda:
        CONDA_ENV
    resources:
        mem_mb=2500,
        runtime=10,
    shell:
        "python -m mexfdi notable-recordings --config {input.cfg}"
        " --thresholds {input.thresholds} --detectors {input.detectors}"
        " --outcomes {input.outcomes} --out-dir {output} 2> {log}"
