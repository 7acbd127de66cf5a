# Stage 3: residual generators, fault signatures and isolation design.
DETECTORS = [d["name"] for d in config["design"]["detectors"]]
PAPER = Path(workflow.basedir) / "workflow" / "lecture"


rule design:
    input:
        cfg=RESOLVED,
        ident="results/data/ident.parquet",
        tune="results/data/tune.parquet",
        models=sorted({f"results/models/{d['model']}.npz" for d in config["design"]["detectors"]}),
    output:
        signatures="results/design/signatures.tsv",
        isolability="results/design/isolability.md",
        banks=expand("results/design/{detector}_bank.npz", detector=DETECTORS),
        detectors=expand("results/design/{detector}.json", detector=DETECTORS),
    params:
        paper=f"--paper {PAPER}" if PAPER.exists() else "",
    log:
        "results/logs/design.log",
    benchmark:
        "results/benchmarks/design.tsv"
    resources:
        mem_mb=4000,
        runtime=20,
    shell:
        "{MEXFDI} design --config {input.cfg} --ident {input.ident} --tune {input.tune}"
        " --models {input.models} {params.paper} --out-dir results/design 2> {log}"
