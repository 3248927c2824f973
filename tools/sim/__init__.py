"""Runs without processes: the offline core loop and lockstep in one process."""
