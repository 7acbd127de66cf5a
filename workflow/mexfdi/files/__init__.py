"""The pipeline's files: telemetry (Parquet, MCAP) and its checks, the lecture's tables, the
results' checksums, the figures (``docs/architecture.md``)."""
