"""tetherjax: in-plane stability of a tethered subsatellite in a density-graded
atmosphere (Onoda & Watanabe), as differentiable, batched JAX kernels.

Importing tetherjax switches JAX to float64 (``jax_enable_x64``): the real parts that
decide stability are 1e-3..1e-5 of the imaginary parts, which single precision cannot
resolve.  If JAX has not started its backend yet, it also asks XLA:CPU for interleaved
vector loops (``XLA_FLAGS``; about 2x faster kernels, the same bits; opt out with
``TETHERJAX_XLA_TUNING=0``; :func:`tetherjax.loop_interleaving` says what happened).
"""

import importlib.metadata as _metadata

import jax as _jax

_jax.config.update("jax_enable_x64", True)

# Before anything starts JAX's backend: interleaved vector loops for the kernels
# (XLA reads LLVM options only from XLA_FLAGS; see tetherjax._numerics.compilation).
from ._numerics.compilation import interleaving as loop_interleaving  # noqa: E402
from ._numerics.compilation import request_interleaving as _request_interleaving  # noqa: E402

_request_interleaving()

from ._model.dynamics import vector_field as vector_field  # noqa: E402
from ._equilibrium.steady_state import Equilibrium as Equilibrium  # noqa: E402
from ._equilibrium.steady_state import equilibrium as equilibrium  # noqa: E402
from ._linearisation.state_matrix import LinearCoefficients as LinearCoefficients  # noqa: E402
from ._linearisation.state_matrix import linear_coefficients as linear_coefficients  # noqa: E402
from ._linearisation.state_matrix import state_matrix as state_matrix  # noqa: E402
from ._model.params import FIELDS as FIELDS  # noqa: E402
from ._model.params import UNITS as UNITS  # noqa: E402
from ._model.params import ParameterError as ParameterError  # noqa: E402
from ._model.params import Params as Params  # noqa: E402
from ._spectrum.quartic import characteristic_polynomial as characteristic_polynomial  # noqa: E402
from ._spectrum.quartic import eigenmodes as eigenmodes  # noqa: E402
from ._spectrum.quartic import eigenvalues as eigenvalues  # noqa: E402
from ._spectrum.quartic import growth_rate as growth_rate  # noqa: E402
from ._spectrum.quartic import least_stable_mode as least_stable_mode  # noqa: E402
from ._spectrum.quartic import note_mode_shape as note_mode_shape  # noqa: E402
from ._stability.routh_hurwitz import boundary_function as boundary_function  # noqa: E402
from ._stability.routh_hurwitz import is_stable as is_stable  # noqa: E402
from ._stability.routh_hurwitz import lambda_crit as lambda_crit  # noqa: E402
from ._stability.routh_hurwitz import lambda_crit_approx as lambda_crit_approx  # noqa: E402
from ._stability.routh_hurwitz import stability_interval as stability_interval  # noqa: E402

# --- boundary search (issue 3; _boundary.py) ---
from ._boundary.search import Boundary as Boundary  # noqa: E402
from ._boundary.search import BoundaryCurve as BoundaryCurve  # noqa: E402
from ._boundary.search import BoundaryError as BoundaryError  # noqa: E402
from ._boundary.search import BoundaryFlag as BoundaryFlag  # noqa: E402
from ._boundary.search import boundary_curve as boundary_curve  # noqa: E402
from ._boundary.search import boundary_value as boundary_value  # noqa: E402
from ._boundary.search import design_search as design_search  # noqa: E402
from ._boundary.search import find_boundary as find_boundary  # noqa: E402
from ._boundary.search import scaled_boundary_function as scaled_boundary_function  # noqa: E402
# --- end boundary ---
# --- sweeps and maps (issue 4; _sweep.py) ---
from ._output.maps import plot_map as plot_map  # noqa: E402
from ._sweep.engine import sweep as sweep  # noqa: E402
from ._sweep.file import SweepFileError as SweepFileError  # noqa: E402
from ._sweep.file import load_sweep_file as load_sweep_file  # noqa: E402
from ._sweep.file import run_sweep_file as run_sweep_file  # noqa: E402
from ._sweep import model_file as _model_file  # noqa: E402, F401  (registers model sweep files)
from ._sweep.store import DryRun as DryRun  # noqa: E402
from ._sweep.store import StoreMismatchError as StoreMismatchError  # noqa: E402
from ._sweep.store import StoreStatus as StoreStatus  # noqa: E402
from ._sweep.store import dry_run as dry_run  # noqa: E402
from ._sweep.store import store_status as store_status  # noqa: E402
# --- end sweeps ---
# --- nonlinear simulation (issue 6; _simulate.py) ---
from ._simulate.nonlinear import Departure as Departure  # noqa: E402
from ._simulate.nonlinear import GrowthComparison as GrowthComparison  # noqa: E402
from ._simulate.nonlinear import GrowthFit as GrowthFit  # noqa: E402
from ._simulate.nonlinear import Solution as Solution  # noqa: E402
from ._simulate.nonlinear import compare_growth_rates as compare_growth_rates  # noqa: E402
from ._simulate.nonlinear import initial_from_mode as initial_from_mode  # noqa: E402
from ._simulate.nonlinear import initial_from_offset as initial_from_offset  # noqa: E402
from ._simulate.nonlinear import jacobi_change as jacobi_change  # noqa: E402
from ._simulate.nonlinear import linear_departure as linear_departure  # noqa: E402
from ._simulate.nonlinear import linear_response as linear_response  # noqa: E402
from ._simulate.nonlinear import measure_growth_rate as measure_growth_rate  # noqa: E402
from ._simulate.nonlinear import mode_amplitude as mode_amplitude  # noqa: E402
from ._simulate.nonlinear import result_message as result_message  # noqa: E402
from ._simulate.nonlinear import simulate as simulate  # noqa: E402
from ._simulate.nonlinear import tolerance_check as tolerance_check  # noqa: E402
# --- end simulation ---
# --- physical front end and atmospheres (issue 7; _system.py, _atmosphere.py) ---
from ._physics.atmosphere import SOLAR_ACTIVITY as SOLAR_ACTIVITY  # noqa: E402
from ._physics.atmosphere import Atmosphere as Atmosphere  # noqa: E402
from ._physics.atmosphere import AtmosphereSample as AtmosphereSample  # noqa: E402
from ._physics.atmosphere import ExponentialAtmosphere as ExponentialAtmosphere  # noqa: E402
from ._physics.msis import MSISAtmosphere as MSISAtmosphere  # noqa: E402
from ._physics.table import TabulatedAtmosphere as TabulatedAtmosphere  # noqa: E402
from ._physics.critical import CriticalInput as CriticalInput  # noqa: E402
from ._physics.operating_point import OperatingPoint as OperatingPoint  # noqa: E402
from ._physics.operating_point import Status as Status  # noqa: E402
from ._physics.system import System as System  # noqa: E402
from ._physics.critical import critical_input as critical_input  # noqa: E402
from ._physics.critical import critical_value as critical_value  # noqa: E402
from ._physics.inputs import SystemInputs as SystemInputs  # noqa: E402
from ._physics.operating_point import operating_point as operating_point  # noqa: E402
from ._physics.operating_point import params_from_system as params_from_system  # noqa: E402
# --- end physical ---
# --- risk under uncertainty (issue 14; _risk/) ---
from ._risk.design import Design as Design  # noqa: E402
from ._risk.design import risk_design as risk_design  # noqa: E402
from ._risk.distributions import LogNormal as LogNormal  # noqa: E402
from ._risk.distributions import Normal as Normal  # noqa: E402
from ._risk.distributions import RiskInputError as RiskInputError  # noqa: E402
from ._risk.distributions import Samples as Samples  # noqa: E402
from ._risk.distributions import TruncatedNormal as TruncatedNormal  # noqa: E402
from ._risk.distributions import Uniform as Uniform  # noqa: E402
from ._risk.estimators import Risk as Risk  # noqa: E402
from ._risk.estimators import risk as risk  # noqa: E402
from ._risk.file import RiskFileError as RiskFileError  # noqa: E402
from ._risk.file import run_risk_file as run_risk_file  # noqa: E402
from ._risk.sensitivity import Sensitivity as Sensitivity  # noqa: E402
from ._risk.sensitivity import risk_sensitivity as risk_sensitivity  # noqa: E402
# --- end risk ---

# --- Hopf criticality on the boundary (issue 13; _criticality/) ---
from ._criticality.hopf import Criticality as Criticality  # noqa: E402
from ._criticality.hopf import CriticalityFlag as CriticalityFlag  # noqa: E402
from ._criticality.hopf import criticality as criticality  # noqa: E402
from ._criticality.hopf import criticality_at as criticality_at  # noqa: E402
from ._criticality.generic import HopfPoint as HopfPoint  # noqa: E402
from ._criticality.generic import model_criticality as model_criticality  # noqa: E402
from ._criticality.limit_cycle import LimitCycle as LimitCycle  # noqa: E402
from ._criticality.limit_cycle import limit_cycle as limit_cycle  # noqa: E402
from ._criticality.lyapunov import HopfCoefficients as HopfCoefficients  # noqa: E402
from ._criticality.lyapunov import hopf_coefficients as hopf_coefficients  # noqa: E402
# --- end criticality ---
# --- hardening (issue 11): model assumptions, store verification ---
from ._equilibrium.steady_state import MAX_TETHER_TO_RADIUS as MAX_TETHER_TO_RADIUS  # noqa: E402
from ._equilibrium.steady_state import assumptions_hold as assumptions_hold  # noqa: E402
from ._model.params import ParameterTypeError as ParameterTypeError  # noqa: E402
from ._sweep.store import StoreVerification as StoreVerification  # noqa: E402
from ._sweep.store import verify_store as verify_store  # noqa: E402
from ._sweep.store import StoreIntegrityWarning as StoreIntegrityWarning  # noqa: E402
from ._sweep.store import open_store as open_store  # noqa: E402
# --- end hardening ---
# --- generic engine: any model f(t, x, p) (issue 17; _model/model.py ... models/) ---
from ._boundary.model_search import BoundaryKind as BoundaryKind  # noqa: E402
from ._boundary.model_search import ModelBoundary as ModelBoundary  # noqa: E402
from ._boundary.model_search import ModelBoundaryCurve as ModelBoundaryCurve  # noqa: E402
from ._equilibrium.newton import ModelEquilibrium as ModelEquilibrium  # noqa: E402
from ._model.model import Model as Model  # noqa: E402
from ._model.model import ModelParams as ModelParams  # noqa: E402
from ._continuation.equilibria import BranchPoint as BranchPoint  # noqa: E402
from ._continuation.equilibria import EquilibriumBranch as EquilibriumBranch  # noqa: E402
from ._continuation.equilibria import continue_equilibria as continue_equilibria  # noqa: E402
from ._continuation.hopf_curve import BautinPoint as BautinPoint  # noqa: E402
from ._continuation.hopf_curve import HopfCurve as HopfCurve  # noqa: E402
from ._continuation.hopf_curve import continue_hopf as continue_hopf  # noqa: E402


def __getattr__(name: str):
    # tetherjax.models (the shipped Model instances) is imported on first use, so
    # that `import tetherjax` stays fast.
    if name == "models":
        import importlib

        return importlib.import_module(".models", __name__)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


# --- end generic engine ---

__all__ = [_name for _name, _value in list(globals().items())
           if not _name.startswith("_") and not isinstance(_value, type(_metadata))]
"""The public names: every name re-exported above (``from ._x import y as y``), in
their order; ``tetherjax.models`` (the shipped models, imported on first use) is
not in it."""

try:
    __version__ = _metadata.version("tetherjax")
except _metadata.PackageNotFoundError:  # running from a source tree without install
    __version__ = "0+unknown"
