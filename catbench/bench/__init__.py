"""Stage 8: metrics, benchmarks and tables."""

from catbench.bench.episodes import load_episodes

__all__ = ["load_episodes"]
