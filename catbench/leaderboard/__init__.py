"""Leaderboard records."""
