#!/usr/bin/env bash
# Stand-in for sbatch/qsub: run the job script detached and print a job id. Submissions are
# listed in .snakemake/local-cluster-jobs.log of the working directory.
set -eu
jobscript="${*: -1}"
nohup bash "$jobscript" > /dev/null 2>&1 &
mkdir -p .snakemake
echo "$! $jobscript" >> .snakemake/local-cluster-jobs.log
echo "$!"
