# Snakemake profile for a SLURM cluster: snakemake --profile workflow/profiles/slurm
# (needs snakemake-executor-plugin-slurm, in the [test] extra). Set slurm_partition and
# slurm_account below to your cluster's; the rest works as shipped (tests/test_slurm.py runs
# it on a one-node cluster, .ci/slurm/start, whose partition and account are these two).
# Every rule declares mem_mb and runtime (minutes), from its jobs' benchmark: files
# (benchmarks/resources.py); the defaults below are for a rule that declares neither.
executor: slurm
jobs: 200
latency-wait: 60
# A job killed by SLURM (scancel, a lost node) is submitted once more.
retries: 1
# Job states from squeue, not sacct: sacct names a cancelled job "CANCELLED by <uid>", which
# snakemake-executor-plugin-slurm 2.8.0 does not take for a failure, so the run would wait for
# it for ever (tests/test_slurm.py). The plugin goes back to sacct where the cluster's
# MinJobAge is too short for squeue to see a job end.
slurm-status-command: squeue
default-resources:
  slurm_partition: "compute"
  slurm_account: "mexfdi"
  mem_mb: 500
  runtime: 5
  cpus_per_task: 1
# One campaign job per shard of 100 runs, instead of the local default's two fat jobs.
configfile: [config/cluster.yaml]
