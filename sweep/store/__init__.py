"""The storage layer: the output folder (its lock, verified parquet parts, the manifest and its schema),
reading a run back, what an earlier run there contributes (resume, grow), provenance."""
