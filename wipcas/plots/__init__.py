"""Matplotlib figures of a run's columns (no other wipcas import)."""
