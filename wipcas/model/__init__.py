"""The derived model: parameters (:mod:`wipcas.model.params`) and the CasADi functions
exported by ``make derive`` (:mod:`wipcas.model.exported`).

The names of the former module ``wipcas.model`` are re-exported here, so
``from wipcas import model; model.plant("derived", "wheel")`` keeps working.
"""
from wipcas.model.exported import (GENERATED_DIR, GENERATED_PACKAGE, INPUT_NAMES, STATE_NAMES,
                                   Actuation, CheckedFunction, PlantVariant, encoders, energy,
                                   function_name, imu, load, matrices, plant, subsystems,
                                   wheel_rates)

__all__ = ["GENERATED_DIR", "GENERATED_PACKAGE", "INPUT_NAMES", "STATE_NAMES", "Actuation",
           "CheckedFunction", "PlantVariant", "encoders", "energy", "function_name", "imu", "load", "matrices",
           "plant", "subsystems", "wheel_rates"]
