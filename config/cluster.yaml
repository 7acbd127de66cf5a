# Merged over config/config.yaml by the SLURM profile (workflow/profiles/slurm): many small
# campaign jobs for a cluster (one shard of 10 runs each) instead of the local default's few,
# fat ones (fifteen cells each). The tables depend on neither (tests/test_workflow.py runs the
# study both ways).
campaign:
  shard_size: 10
  shards_per_job: 1
