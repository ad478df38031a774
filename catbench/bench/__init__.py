"""Stage 8: metrics, benchmarks and tables."""
