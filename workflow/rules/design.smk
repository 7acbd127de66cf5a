# Stage 3: residual generators, fault signatures and isolation design.
from mexfdi.files.lecture import LECTURE_DIR

DETECTORS = [d["name"] for d in config["design"]["detectors"]]


rule design:
    input:
        cfg=RESOLVED,
        ident="results/data/ident.parquet",
        tune="results/data/tune.parquet",
        models=sorted(
            {f"results/models/{d['model']}.npz" for d in config["design"]["detectors"]}
        ),
    output:
        signatures="results/design/signatures.tsv",
        isolability="results/design/isolability.md",
        banks=expand("results/design/{detector}_bank.npz", detector=DETECTORS),
        detectors=expand("results/design/{detector}.json", detector=DETECTORS),
    log:
        "results/logs/design.log",
    benchmark:
        "results/benchmarks/design.tsv"
    priority: 2
    conda:
        CONDA_ENV
    resources:
        # The limit the config check holds the design's estimated memory to
        # (mexfdi.config.costs.DESIGN_MEM_MB; the default study's job peaks at 0.6 GB).
        mem_mb=4000,
        runtime=5,
    params:
        # The lecture's signature tables go into signatures.tsv beside ours.
        lecture=LECTURE_DIR,
        out_dir=subpath(output.signatures, parent=True),
    shell:
        "python -m mexfdi design --config {input.cfg} --ident {input.ident} --tune {input.tune}"
        " --models {input.models} --lecture {params.lecture:q} --out-dir {params.out_dir}"
        " 2> {log}"
