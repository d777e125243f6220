"""Limits of the plant that every loop shares: when the vehicle has fallen, when a run has
diverged (README, "Command line, exit codes and run directories")."""
from __future__ import annotations

import math

#: |theta| at which the vehicle has fallen, rad (the pendulum is horizontal)
FALL_ANGLE = math.pi / 2
#: a state entry above this (or not finite) means the run diverged
DIVERGENCE_LIMIT = 1e6
