"""catbench: a benchmark for safety-critical driving on MuJoCo physics (CAT, CoRL 2023, reproduced)."""

__version__ = "0.1.0"
