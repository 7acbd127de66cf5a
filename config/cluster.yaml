# Merged over config/config.yaml by the SLURM profile (workflow/profiles/slurm): one campaign
# job per shard (a cell of 100 runs, 1-7 s of work) instead of the local default's two fat
# jobs of fifteen shards; a SLURM job costs about 10 s besides its work (two Snakemake
# start-ups, the job step's among them), so smaller shards would mostly wait. The tables
# depend on neither (tests/test_workflow.py runs the study both ways).
campaign:
  shard_size: 100
  shards_per_job: 1
