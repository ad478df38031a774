"""Stage 3: the Gymnasium driving env."""
