# A cluster executor on one machine: the generic cluster plugin submitting through a local
# script. CI runs config/test.yaml through it to show the workflow is cluster-ready (every job
# independent, inputs and outputs declared, no shared state) and compares the tables with a
# local run.
executor: cluster-generic
cluster-generic-submit-cmd: "bash workflow/profiles/local-cluster/submit.sh"
jobs: 4
latency-wait: 2
seconds-between-status-checks: 1
max-jobs-per-timespan: "100/1s"
