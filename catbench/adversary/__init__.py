"""Stage 5: adversarial generators and the ego rollout buffer."""
