"""One module per pipeline stage (a CLI subcommand, a Snakemake rule): each reads and writes
the files its rule names; no stage imports another (``docs/architecture.md``)."""
