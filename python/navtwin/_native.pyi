"""Type stubs of navtwin._native, the Rust extension (python/src/lib.rs).

Arrays are numpy float64 arrays of any layout; every result array is new, C-ordered and
writable. Units are the inputs' (the lab's: millimetres).
"""

from typing import Any, Dict, List, Optional, Sequence, Tuple, TypedDict

import numpy as np
import numpy.typing as npt

F64 = npt.NDArray[np.float64]

class NavtwinError(ValueError):
    """A computation the navtwin core or a scenario refused."""

class CalibrationRefused(NavtwinError):
    """A calibration refused by its quality gates."""

def register(fixed: F64, moving: F64) -> Tuple[F64, F64, float]:
    """Rigid registration fixed ≈ R @ moving + t of two (N, 3) sets (N ≥ 3, paired by row):
    (R (3, 3) with det +1, t (3,), FRE RMS)."""

def register_residuals(fixed: F64, moving: F64) -> F64:
    """Per-point residuals ‖fixed − (R·moving + t)‖ of :func:`register`, (N,)."""

class AffineFit(TypedDict):
    linear: F64
    translation: F64
    fre: float
    residuals: F64
    determinant: float
    scales: F64
    shear_deg: float
    orthogonality_error: float
    orthogonal_part: F64

def register_analytic(fixed: F64, moving: F64) -> AffineFit:
    """The analytic affine solve fixed ≈ A @ moving + t (N ≥ 4, not coplanar)."""

def fre_expected(fiducials: F64, fle_rms: float) -> float:
    """Expected RMS FRE (FWM 1998) for isotropic FLE of RMS ``fle_rms`` (3-D)."""

def tre_expected(fiducials: F64, targets: F64, fle_rms: float) -> F64:
    """Expected RMS TRE (FWM 1998) at each of the (M, 3) targets, (M,)."""

class PivotResult(TypedDict):
    tip_in_marker: F64
    pivot_in_tracker: F64
    rms: float
    mean_distance: float
    distances: F64
    n_poses: int
    n_outliers: int
    outliers: List[int]
    spread_deg: float

def pivot(
    poses_k_t_i: F64, max_rms: Optional[float] = None, min_spread_deg: Optional[float] = None
) -> PivotResult:
    """Pivot calibration from (N, 4, 4) marker poses K_T_I (defaults: max_rms 1 mm,
    min_spread_deg 15)."""

class SpinResult(TypedDict):
    axis_in_marker: F64
    rms: float
    n_rotations: int
    spread_deg: float

def spin(poses_k_t_i: F64, max_residual: Optional[float] = None) -> SpinResult:
    """Spin calibration: the shaft axis in the marker frame (sign not fixed by spin alone)."""

def marker_check(
    markers: Sequence[F64],
    *,
    spheres: int = 4,
    d_min: float = 50.0,
    d_max: float = 100.0,
    delta_d_min: float = 5.0,
    delta_alpha_min_deg: float = 2.0,
) -> Dict[str, Any]:
    """Checks markers ((n, 3) arrays) against the design rules and every pair for
    distinguishability: ``{"markers": [...], "pairs": [...], "valid": bool}``."""

def marker_design(
    count: int = 4,
    seed: int = 1,
    extent: Tuple[float, float, float] = (100.0, 100.0, 30.0),
    max_attempts: int = 200000,
    *,
    spheres: int = 4,
    d_min: float = 50.0,
    d_max: float = 100.0,
    delta_d_min: float = 5.0,
    delta_alpha_min_deg: float = 2.0,
) -> List[F64]:
    """``count`` mutually distinguishable markers, each (spheres, 3), by seeded search."""

def run_scenario_raw(
    scenario: str, seed: Optional[int], trials: int, size: str, out: Optional[str]
) -> Dict[str, Any]:
    """The raw pieces of :class:`navtwin.Result`; use :func:`navtwin.run`."""

class RigidBody(TypedDict):
    id: int
    pose: F64
    markers: F64
    mean_error_mm: float
    tracking_valid: bool

class Frame(TypedDict):
    frame_number: int
    timestamp_s: float
    latency_ms: float
    rigid_bodies: Dict[str, RigidBody]
    unlabelled: F64

class Lab:
    """The simulated lab frame by frame: the tracker filming the pointer on fiducial 0
    and the mock-up's marker."""

    def __init__(self, params: str, seed: int = 1, calibration: str = "wand") -> None: ...
    @property
    def seed(self) -> int: ...
    @property
    def next_time(self) -> float:
        """Exposure time of the next frame (s)."""
    def frame(self, t: Optional[float] = None) -> Frame:
        """The first frame exposed at or after ``t`` (s), else the next frame."""
