"""Stage 6: driving agents (replay, IDM, RL)."""
