# Stage 7: the whole study again at other root seeds (target replication, not part of all).
# Each replica is this workflow as a module whose files are under
# results/replication/seed{seed}/, one job per stage as the study's; a replica's config has
# no replicas of its own. Then every replica's headline detectors on fault-free plants that
# no replica drew, and the table.
from mexfdi.config import replication as mexfdi_replication

REPLICA_SEEDS = list(mexfdi_replication.seeds(config))
UNSEEN_JOBS = mexfdi_replication.unseen_chunks(config)
REPLICA = "results/replication/seed{seed}/results/"


if REPLICA_SEEDS:

    module replica:
        snakefile:
            "../../Snakefile"
        config:
            mexfdi_replication.replica(config, REPLICA_SEEDS[0])
        prefix:
            "results/replication/seed{seed}"

    use rule * from replica exclude all, notable_recordings, resolved_config as replica_*

    # The one file that differs between replicas: the config, at the replica's seed.
    use rule resolved_config from replica as replica_resolved_config with:
        params:
            text=lambda wildcards: mexfdi_config.canonical(
                mexfdi_replication.replica(config, int(wildcards.seed))
            ),

    for job_index, unseen in enumerate(UNSEEN_JOBS):

        rule:
            name:
                f"replication_unseen_{job_index}"
            input:
                cfg=RESOLVED,
                thresholds=expand(
                    f"{REPLICA}tuning/thresholds.json", seed=REPLICA_SEEDS
                ),
                detectors=expand(
                    f"{REPLICA}design/{{detector}}.json",
                    seed=REPLICA_SEEDS,
                    detector=DETECTORS,
                ),
                banks=expand(
                    f"{REPLICA}design/{{detector}}_bank.npz",
                    seed=REPLICA_SEEDS,
                    detector=DETECTORS,
                ),
            output:
                f"results/replication/unseen/{unseen.start}_{unseen.stop}.parquet",
            log:
                f"results/logs/replication/unseen_{job_index}.log",
            benchmark:
                f"results/benchmarks/replication/unseen_{job_index}.tsv"
            conda:
                CONDA_ENV
            resources:
                mem_mb=3000,
                runtime=30,
            params:
                seeds=REPLICA_SEEDS,
                runs=f"{unseen.start}:{unseen.stop}",
            shell:
                "python -m mexfdi replication-unseen --config {input.cfg}"
                " --seeds {params.seeds} --thresholds {input.thresholds}"
                " --detectors {input.detectors} --runs {params.runs} --out {output}"
                " 2> {log}"

    rule replication:
        input:
            headline=expand(
                f"{REPLICA}tables/{{detector}}_headline.tsv",
                seed=REPLICA_SEEDS,
                detector=DETECTORS,
            ),
            unseen=[
                f"results/replication/unseen/{u.start}_{u.stop}.parquet"
                for u in UNSEEN_JOBS
            ],
        output:
            tsv="results/tables/replication.tsv",
            md=report(
                "results/tables/replication.md",
                caption="../report/replication.rst",
                category="Tables",
                subcategory="Replication",
            ),
        log:
            "results/logs/replication.log",
        benchmark:
            "results/benchmarks/replication.tsv"
        conda:
            CONDA_ENV
        resources:
            mem_mb=1000,
            runtime=5,
        params:
            seeds=REPLICA_SEEDS,
            unseen_runs=sum(len(u) for u in UNSEEN_JOBS),
            out_dir=subpath(output.tsv, parent=True),
        shell:
            "python -m mexfdi replication --seeds {params.seeds}"
            " --headline {input.headline} --unseen {input.unseen}"
            " --unseen-runs {params.unseen_runs} --out-dir {params.out_dir} 2> {log}"
