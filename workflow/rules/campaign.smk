# Stage 5: the Monte-Carlo campaign's shards dealt into jobs (a rule per job: a rule's outputs
# cannot vary in number with a wildcard), and the tables.
from mexfdi.campaign.shards import shards as campaign_shards
from mexfdi.files.lecture import manifest, our_table_specs

SHARDS = [s.id for s in campaign_shards(config)]
# The lecture's tables unless tables.lecture is false (mexfdi.config.lecture_tables).
LECTURE = mexfdi_config.lecture_tables(config)
TABLE_IDS = [spec.id for spec in manifest()] if LECTURE else []
OUR_TABLE_IDS = [
    spec.id
    for spec in our_table_specs(
        {d["name"]: d["faults"] for d in config["design"]["detectors"]}
    )
]


# Costliest first, after the critical path (models.smk), so the last to start is not the
# longest.
WEIGHT_RANK = {
    j.id: rank for rank, j in enumerate(sorted(CAMPAIGN_JOBS, key=lambda j: j.weight))
}


for job in CAMPAIGN_JOBS:

    rule:
        name:
            f"campaign_{job.id}"
        input:
            cfg=RESOLVED,
            thresholds="results/tuning/thresholds.json",
            detectors=rules.design.output.detectors,
            banks=rules.design.output.banks,
        output:
            outcomes=[f"results/campaign/{s.id}.parquet" for s in job.shards],
            # What the job measured (process and wall times): not part of the outcomes,
            # which are the same bits on any machine.
            timing=[f"results/timing/campaign/{s.id}.parquet" for s in job.shards],
        log:
            f"results/logs/campaign/{job.id}.log",
        benchmark:
            f"results/benchmarks/campaign/{job.id}.tsv"
        priority: WEIGHT_RANK[job.id] - len(CAMPAIGN_JOBS)
        conda:
            CONDA_ENV
        resources:
            mem_mb=2000,
            runtime=5 + len(job.shards),
        params:
            shards=[s.id for s in job.shards],
            # Finished batches of runs, kept beside the outcomes until the job ends: a rerun of
            # an interrupted job judges only the rest (mexfdi.campaign.resume). From the
            # output, so that a replica's (replication.smk) is under its own folder.
            outcomes_dir=subpath(
                lambda wildcards, output: output.outcomes[0], parent=True
            ),
            job=job.id,
        shell:
            "python -m mexfdi campaign-shard --config {input.cfg} --shard {params.shards}"
            " --thresholds {input.thresholds} --detectors {input.detectors}"
            " --out {output.outcomes} --timing {output.timing}"
            " --resume-dir {params.outcomes_dir}/.resume-{params.job} 2> {log}"


rule tables:
    input:
        cfg=RESOLVED,
        thresholds="results/tuning/thresholds.json",
        outcomes=expand("results/campaign/{shard}.parquet", shard=SHARDS),
        timing=expand("results/timing/campaign/{shard}.parquet", shard=SHARDS),
    output:
        # The report shows the HTML pages inline; it offers any other text as a download.
        lecture=report(
            expand("results/tables/{id}.html", id=TABLE_IDS),
            caption="../report/tables.rst",
            category="Tables",
            subcategory="Lecture tables",
        ),
        lecture_text=expand(
            "results/tables/{id}.{ext}", id=TABLE_IDS, ext=["tsv", "md", "tex"]
        ),
        vs_lecture=report(
            expand("results/tables/{id}_vs_lecture.html", id=TABLE_IDS),
            caption="../report/vs_lecture.rst",
            category="Tables",
            subcategory="vs lecture",
        ),
        vs_lecture_md=expand("results/tables/{id}_vs_lecture.md", id=TABLE_IDS),
        ours=expand(
            "results/tables/{id}.{ext}",
            id=OUR_TABLE_IDS,
            ext=["tsv", "md", "html", "tex"],
        ),
        headline=report(
            expand("results/tables/{detector}_headline.html", detector=DETECTORS),
            caption="../report/headline.rst",
            category="Tables",
            subcategory="Headline",
        ),
        headline_text=expand(
            "results/tables/{detector}_headline.{ext}",
            detector=DETECTORS,
            ext=["tsv", "md", "tex"],
        ),
        headline_vs_lecture=report(
            expand(
                "results/tables/{detector}_headline_vs_lecture.html",
                detector=DETECTORS if LECTURE else [],
            ),
            caption="../report/headline_vs_lecture.rst",
            category="Tables",
            subcategory="Headline",
        ),
        headline_vs_lecture_md=expand(
            "results/tables/{detector}_headline_vs_lecture.md",
            detector=DETECTORS if LECTURE else [],
        ),
        failures=report(
            "results/tables/failures.html",
            caption="../report/failures.rst",
            category="Monte-Carlo campaign",
        ),
        failures_text=["results/tables/failures.tsv", "results/tables/failures.md"],
        cpu_time=report(
            "results/timing/cpu_time.html",
            caption="../report/cpu_time.rst",
            category="Monte-Carlo campaign",
        ),
        cpu_time_text=["results/timing/cpu_time.tsv", "results/timing/cpu_time.md"],
        detection_times=report(
            expand(
                "results/tables/{detector}_detection_times.png", detector=DETECTORS
            ),
            caption="../report/detection_times.rst",
            category="Monte-Carlo campaign",
        ),
    log:
        "results/logs/tables.log",
    benchmark:
        "results/benchmarks/tables.tsv"
    conda:
        CONDA_ENV
    resources:
        mem_mb=1000,
        runtime=5,
    params:
        out_dir=subpath(output.failures, parent=True),
        timing_dir=subpath(output.cpu_time, parent=True),
    shell:
        "python -m mexfdi tables --config {input.cfg} --outcomes {input.outcomes}"
        " --timing {input.timing} --thresholds {input.thresholds}"
        " --out-dir {params.out_dir} --timing-dir {params.timing_dir} 2> {log}"
