# Stage 5: the Monte-Carlo campaign in independent shards, and the lecture's tables.
from mexfdi.campaign import shards as campaign_shards

SHARDS = [s.id for s in campaign_shards(config)]
# The lecture's tables unless tables.lecture is false (mexfdi.config.lecture_tables).
LECTURE = mexfdi_config.lecture_tables(config)
TABLE_IDS = [r["table"] for r in __import__("csv").DictReader(
    open(Path(workflow.basedir) / "workflow" / "lecture" / "manifest.tsv"), delimiter="\t")
] if LECTURE else []


rule campaign_shard:
    input:
        cfg=RESOLVED,
        thresholds="results/tuning/thresholds.json",
        detectors=rules.design.output.detectors,
        banks=rules.design.output.banks,
    output:
        "results/campaign/{shard}.parquet",
    wildcard_constraints:
        shard="|".join(__import__("re").escape(s) for s in SHARDS),
    log:
        "results/logs/campaign/{shard}.log",
    benchmark:
        "results/benchmarks/campaign/{shard}.tsv"
    resources:
        mem_mb=3000,
        runtime=15,
    shell:
        "{MEXFDI} campaign-shard --config {input.cfg} --shard {wildcards.shard}"
        " --thresholds {input.thresholds} --detectors {input.detectors} --out {output} 2> {log}"


rule tables:
    input:
        cfg=RESOLVED,
        thresholds="results/tuning/thresholds.json",
        outcomes=expand("results/campaign/{shard}.parquet", shard=SHARDS),
    output:
        report(
            expand("results/tables/{id}.tsv", id=TABLE_IDS),
            caption="../report/tables.rst",
            category="Tables",
            subcategory="Lecture tables",
        ),
        expand("results/tables/{id}.{ext}", id=TABLE_IDS, ext=["md", "tex"]),
        report(
            expand("results/tables/{id}_vs_lecture.md", id=TABLE_IDS),
            caption="../report/tables.rst",
            category="Tables",
            subcategory="vs lecture",
        ),
        expand(
            "results/tables/{detector}_{setting}.{ext}",
            detector=DETECTORS,
            setting=["tuned_sigma", "tuned_th", "cusum", "chi2", "adaptive", "matched"],
            ext=["tsv", "md", "tex"],
        ),
        report(
            expand("results/tables/{detector}_headline.md", detector=DETECTORS),
            caption="../report/headline.rst",
            category="Tables",
            subcategory="Headline",
        ),
        expand("results/tables/{detector}_headline.{ext}", detector=DETECTORS,
               ext=["tsv", "tex"]),
        report(
            expand("results/tables/{detector}_headline_vs_lecture.md",
                   detector=DETECTORS if LECTURE else []),
            caption="../report/headline.rst",
            category="Tables",
            subcategory="Headline",
        ),
        report(
            "results/tables/failures.md",
            caption="../report/failures.rst",
            category="Monte-Carlo campaign",
        ),
        "results/tables/failures.tsv",
        report(
            expand("results/tables/{detector}_detection_times.png", detector=DETECTORS),
            caption="../report/detection_times.rst",
            category="Monte-Carlo campaign",
        ),
    log:
        "results/logs/tables.log",
    benchmark:
        "results/benchmarks/tables.tsv"
    resources:
        mem_mb=2000,
        runtime=10,
    shell:
        "{MEXFDI} tables --config {input.cfg} --outcomes {input.outcomes}"
        " --thresholds {input.thresholds} --out-dir results/tables 2> {log}"
