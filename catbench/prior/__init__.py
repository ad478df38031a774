"""Stage 4: the learned traffic prior."""
