"""Offscreen rendering of episodes."""
