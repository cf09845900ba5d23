"""twinrotor: the Twin Rotor MIMO System, modelled, controlled and simulated.

The public API, re-exported from its modules (nothing is defined here).
"""

import twinrotor._jit  # noqa: F401  (first: sets numba's cache folder for every kernel)
from twinrotor.config import ConfigError, SimulationConfig, SimulationOptions, load_config
from twinrotor.control.base import ControllerDesign, ControllerError, SampledController
from twinrotor.control.designs import CONTROLLERS, CascadeController
from twinrotor.gym.registration import register_on_gymnasium_import
from twinrotor.identify import IdentificationResult, identify
from twinrotor.model.terms import (
    coriolis_matrix,
    dynamics,
    friction_vector,
    gamma_vector,
    gravity_vector,
    input_matrix,
    mass_matrix,
    n_matrix,
    torque_vector,
)
from twinrotor.parameters import PRESETS, ParameterError, Parameters
from twinrotor.references import (
    ConstantReference,
    MultisineReference,
    PaperReference,
    StepReference,
)
from twinrotor.simulation.batch import BatchResult, simulate_batch
from twinrotor.simulation.run import Result, SimulationDiverged, simulate

__version__ = "0.1.0"

register_on_gymnasium_import()  # TwinRotor-v0, without importing Gymnasium here

__all__ = [
    "CONTROLLERS",
    "PRESETS",
    "BatchResult",
    "CascadeController",
    "ConfigError",
    "ConstantReference",
    "ControllerDesign",
    "ControllerError",
    "IdentificationResult",
    "MultisineReference",
    "PaperReference",
    "ParameterError",
    "Parameters",
    "Result",
    "SampledController",
    "SimulationConfig",
    "SimulationDiverged",
    "SimulationOptions",
    "StepReference",
    "coriolis_matrix",
    "dynamics",
    "friction_vector",
    "gamma_vector",
    "gravity_vector",
    "identify",
    "input_matrix",
    "load_config",
    "mass_matrix",
    "n_matrix",
    "simulate",
    "simulate_batch",
    "torque_vector",
]
