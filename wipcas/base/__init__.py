"""Foundations every layer may use: errors, option enums, signal handling, the version."""
