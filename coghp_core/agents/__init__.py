"""Agents: one per file, each with its default config and loss functions."""
