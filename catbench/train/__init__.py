"""Stage 7: training pipelines."""
