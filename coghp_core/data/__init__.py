"""Offline OGBench data: generation, loading with validation, goal and subgoal sampling."""
