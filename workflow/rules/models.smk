# Stage 2: order sweeps of the configured model sets, selection, the lecture's VAF table.
MODELS = [m["name"] for m in config["ident"]["models"]]
# Priorities: the longest jobs (PEM sweeps) first, then the path to the campaign, so the
# campaign's jobs start together; the rest fills the cores around them.
DETECTOR_MODELS = {d["model"] for d in config["design"]["detectors"]}
PEM_MODELS = {m["name"] for m in config["ident"]["models"] if m["method"] == "pem"}
SWEEP_PRIORITY = {
    m: 3 if m in PEM_MODELS else (2 if m in DETECTOR_MODELS else FILL_PRIORITY)
    for m in MODELS
}


rule model_sweep:
    input:
        cfg=RESOLVED,
        ident="results/data/ident.parquet",
        valid="results/data/valid.parquet",
    output:
        sweep="results/ident/sweep/{model}.tsv",
        vaf_plot=report(
            "results/ident/{model}_vaf.png",
            caption="../report/vaf.rst",
            category="Identification",
            subcategory="VAF against order",
        ),
        sv_plot=report(
            "results/ident/{model}_sv.png",
            caption="../report/singular_values.rst",
            category="Identification",
            subcategory="Singular values",
        ),
        model="results/models/{model}.npz",
    log:
        "results/logs/models/{model}.log",
    benchmark:
        "results/benchmarks/models/{model}.tsv"
    wildcard_constraints:
        model="|".join(MODELS),
    priority: lambda w: SWEEP_PRIORITY[w.model]
    conda:
        CONDA_ENV
    resources:
        mem_mb=1000,
        runtime=10,
    shell:
        "python -m mexfdi models --config {input.cfg} --model {wildcards.model}"
        " --ident {input.ident} --valid {input.valid} --sweep {output.sweep}"
        " --vaf-plot {output.vaf_plot} --sv-plot {output.sv_plot} --out {output.model}"
        " 2> {log}"


rule vaf_table:
    input:
        expand("results/ident/sweep/{model}.tsv", model=MODELS),
    output:
        order_sweep="results/ident/order_sweep.tsv",
        vaf_table="results/ident/vaf_table.tsv",
        # The page the report shows inline, written beside the TSV.
        vaf_html=report(
            "results/ident/vaf_table.html",
            caption="../report/tables.rst",
            category="Tables",
            subcategory="VAF table",
        ),
    log:
        "results/logs/models/vaf_table.log",
    benchmark:
        "results/benchmarks/models/vaf_table.tsv"
    priority: FILL_PRIORITY
    conda:
        CONDA_ENV
    shell:
        "python -m mexfdi vaf-table --sweeps {input} --order-sweep {output.order_sweep}"
        " --vaf-table {output.vaf_table} 2> {log}"


rule models:
    input:
        rules.vaf_table.output,
        expand("results/models/{model}.npz", model=MODELS),
        expand("results/ident/{model}_{plot}.png", model=MODELS, plot=["vaf", "sv"]),
