"""ehss: high-precision position control of electrohydraulic servo systems.

The public API; everything else lives in private modules.  See README.md and docs/api.md.
"""

from . import _jit

_jit.install()  # before any kernel module is imported: caches keyed by the kernels' source

from .sim._batch import Variant, simulate_batch
from .control._controllers import ALPHA2_DOT_METHODS, PpfDesoRiseController, RiseController
from .inputs._expressions import Expression, ExpressionError, parse_expression
from .control._observers import eso_error_matrices
from .control._open_loop import OpenLoopInput
from .control._pi import PIController
from .model._plant import PlantParameters
from .control._ppf import PrescribedPerformance
from .sim._realtime import RealTimeController
from .control._registry import ControllerSpec, register_controller, registered_controllers
from .model._rig import Computation, EndStops, Friction, Sensors, Valve
from .files._scenario import (
    InitialState,
    Scenario,
    ScenarioError,
    SimulationSettings,
    bundled_scenarios,
    load_scenario,
    scenario_from_dict,
)
from .sim._simulate import SimulationInputs, SimulationResult, metric_names, prepare, simulate

# the baselines (docs/controllers.md), registered after the paper's controllers
from .control._adrc import AdrcController
from .control._arc import AdaptiveRobustController
from .control._backstepping_eso import BacksteppingEsoController
from .control._pid_ff import PidFeedforwardController
from .control._smc import SlidingModeController
from .apps._tune import TuneObjective, robust_objective
from ._version import __version__

__all__ = [
    "AdaptiveRobustController",
    "AdrcController",
    "BacksteppingEsoController",
    "PidFeedforwardController",
    "SlidingModeController",
    "ALPHA2_DOT_METHODS",
    "Computation",
    "ControllerSpec",
    "EndStops",
    "Expression",
    "ExpressionError",
    "Friction",
    "InitialState",
    "OpenLoopInput",
    "PIController",
    "PlantParameters",
    "PpfDesoRiseController",
    "PrescribedPerformance",
    "RealTimeController",
    "RiseController",
    "Scenario",
    "ScenarioError",
    "SimulationInputs",
    "SimulationResult",
    "Sensors",
    "SimulationSettings",
    "TuneObjective",
    "Valve",
    "Variant",
    "__version__",
    "bundled_scenarios",
    "eso_error_matrices",
    "load_scenario",
    "metric_names",
    "parse_expression",
    "prepare",
    "register_controller",
    "registered_controllers",
    "robust_objective",
    "scenario_from_dict",
    "simulate",
    "simulate_batch",
]
