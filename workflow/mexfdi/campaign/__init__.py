"""The Monte-Carlo campaign's batches: cells of runs simulated and judged under every setting
(``cells``), the campaign's shards and jobs (``shards``), the metrics of a cell (``metrics``)
and the plant's failure pattern (``failures``) (``docs/architecture.md``)."""
