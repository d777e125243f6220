"""Scenarios, the closed-loop graph, its compiler, the integrators, results and metrics."""
