"""Scenario files (TOML load and dump), shipped scenarios, run directories and tables."""
