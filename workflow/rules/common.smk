# The config is validated once, as the workflow loads: mexfdi.config's schema and cross-key
# rules give one-line messages naming the key; Snakemake's validator checks the same schema.
from mexfdi import config as mexfdi_config
from mexfdi import jobenv
from mexfdi.stages import provenance as mexfdi_provenance
from mexfdi.campaign.shards import jobs as campaign_jobs

mexfdi_config.validate(config)
validate(config, str(Path(workflow.basedir) / "config" / "schema.yaml"))
# A large study says what it will cost before it starts (a typo in campaign.runs shows here).
if mexfdi_config.campaign_cpu_hours(config) > 1.0:
    logger.warning(mexfdi_config.campaign_estimate(config))

RESOLVED = "results/config.json"
CAMPAIGN_JOBS = campaign_jobs(config)
# Below every campaign job (priorities: models.smk): the jobs that fill the cores around them.
FILL_PRIORITY = -len(CAMPAIGN_JOBS) - 1
# The conda environment (--sdm conda) holds the dependencies only, so every shell job finds
# this tree's library first on PYTHONPATH; the prefix also sets mexfdi.jobenv's environment.
CONDA_ENV = "../../envs/mexfdi.yaml"
LIB = str(Path(workflow.basedir) / "workflow")
shell.prefix(
    "set -euo pipefail; export PYTHONPATH={LIB:q}${{PYTHONPATH:+:$PYTHONPATH}}; "
    + jobenv.exports().replace("{", "{{").replace("}", "}}")
)
# No rule declares threads: every job runs on one thread (Snakemake sets the BLAS threads to 1).


rule resolved_config:
    """The merged, validated config every stage reads; rewritten when the config changes."""
    output:
        cfg=RESOLVED,
        # Its validation stamp: the stages' jobs read RESOLVED without validating it again.
        stamp=str(mexfdi_config.stamp_path(RESOLVED)),
    log:
        "results/logs/config.log",
    benchmark:
        "results/benchmarks/config.tsv"
    conda:
        CONDA_ENV
    params:
        # A shell job: a run: block would load the whole workflow again in a second process.
        text=mexfdi_config.canonical(config),
    shell:
        "printf '%s' {params.text:q} | python -m mexfdi config --config - --out {output.cfg}"
        " 2> {log}"


rule provenance:
    """What computed the study (commit, config, packages, CPU, the BLAS kernel and numerics
    in use), recorded by a job run as every stage's is."""
    input:
        cfg=RESOLVED,
    output:
        report(
            "results/provenance.json",
            caption="../report/provenance.rst",
            category="Provenance",
        ),
    log:
        "results/logs/provenance.log",
    benchmark:
        "results/benchmarks/provenance.tsv"
    conda:
        CONDA_ENV
    resources:
        mem_mb=500,
        runtime=5,
    params:
        # Rewritten when the code changes (Snakemake reruns a job whose params changed).
        code=mexfdi_provenance.git_record(workflow.basedir),
        root=workflow.basedir,
    shell:
        "python -m mexfdi provenance --config {input.cfg} --out {output}"
        " --root {params.root:q} 2> {log}"
