"""navtwin from Python: the navigation core of the navtwin lab twin, numpy in and out.

The functions are the same navtwin-core code the ``navtwin`` command line runs
(``navtwin register``, ``tre``, ``pivot``, ``spin``, ``marker check|design``, ``run``).
Arrays are numpy float64 of any memory layout (C, Fortran or strided); results are new
float64 arrays. A wrong type raises ``TypeError``, a wrong shape or a non-finite value
``ValueError``, and a refusal of the core ``NavtwinError`` (a ``ValueError``;
``CalibrationRefused`` for a calibration its quality gates refuse). Units are the
inputs' (the lab's are millimetres).

Example::

    import numpy as np, navtwin
    R, t, fre = navtwin.register(fixed, moving)   # fixed ≈ R @ moving + t
    result = navtwin.run("scenarios/fixed_mockup.toml", size="ci")
    result.figures["fixed_fre36_mm"]["twin"]
    lab = navtwin.Lab("scenarios/params.toml", seed=1)
    frame = lab.frame(0.5)                         # rigid bodies and markers as arrays
"""

from __future__ import annotations

import json
import os
from typing import Any, Dict, List, Optional, Union

import numpy as np

from . import _native
from ._native import (
    CalibrationRefused,
    Lab,
    NavtwinError,
    fre_expected,
    marker_check,
    marker_design,
    pivot,
    register,
    register_analytic,
    register_residuals,
    spin,
    tre_expected,
)

__all__ = [
    "CalibrationRefused",
    "Lab",
    "NavtwinError",
    "Result",
    "fre_expected",
    "marker_check",
    "marker_design",
    "pivot",
    "register",
    "register_analytic",
    "register_residuals",
    "run",
    "spin",
    "tre_expected",
]


class Result:
    """What :func:`run` produced.

    Attributes:
        meta: ``{"scenario", "seed", "trials", "size"}`` of the run.
        summary: the thesis figures exactly as ``summary.json``'s ``"figures"`` list.
        figures: the same, as a dict keyed by figure key (``"fixed_fre36_mm"``, …), each
            ``{"label", "thesis": [lo, hi], "twin", "within", "basis", ["note"]}``.
        metrics: the per-trial metric names, in column order.
        trials_array: the per-trial table as a numpy structured array with fields
            ``trial`` (int64), ``seed`` (uint64) and one float64 field per metric,
            as ``trials.csv`` holds it.
        trials: that table as a pandas DataFrame when pandas is installed, else the
            structured array.
        notes: trial 0's notes.
    """

    def __init__(self, raw: Dict[str, Any]) -> None:
        self.meta: Dict[str, Any] = dict(raw["meta"])
        self.summary: List[Dict[str, Any]] = json.loads(raw["figures_json"])
        self.figures: Dict[str, Dict[str, Any]] = {
            f["key"]: {k: v for k, v in f.items() if k != "key"} for f in self.summary
        }
        self.metrics: List[str] = list(raw["names"])
        self.notes: List[str] = list(raw["notes"])
        values = np.asarray(raw["values"], dtype=np.float64)
        dtype = np.dtype(
            [("trial", "<i8"), ("seed", "<u8")] + [(n, "<f8") for n in self.metrics]
        )
        table = np.zeros(len(raw["trial"]), dtype=dtype)
        table["trial"] = np.asarray(raw["trial"], dtype=np.int64)
        table["seed"] = np.asarray(raw["seed"], dtype=np.uint64)
        for c, name in enumerate(self.metrics):
            table[name] = values[:, c]
        self.trials_array: np.ndarray = table
        try:
            import pandas as pd  # type: ignore[import-not-found]
        except ImportError:
            self.trials: Any = table
        else:
            self.trials = pd.DataFrame.from_records(table)

    def __repr__(self) -> str:
        m = self.meta
        return (
            f"<navtwin.Result {m['scenario']!r}: seed {m['seed']}, "
            f"{len(self.trials_array)} trial(s), size {m['size']}, "
            f"{len(self.summary)} thesis figure(s)>"
        )


def _count(name: str, value: Any, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise TypeError(f"{name}: expected an int, got {type(value).__name__}")
    v = int(value)
    if v < minimum:
        raise ValueError(f"{name}: must be at least {minimum}, got {v}")
    return v


def run(
    scenario: Union[str, "os.PathLike[str]"],
    seed: Optional[int] = None,
    trials: int = 1,
    size: str = "full",
    out: Optional[Union[str, "os.PathLike[str]"]] = None,
) -> Result:
    """Runs a scenario file, as ``navtwin run SCENARIO [--seed N] [--trials N] [--size S]``.

    The trials run in parallel (rayon) with the GIL released, so other Python threads
    keep running. Trial ``i`` has the seed the CLI gives it, so the figures equal the
    CLI's ``summary.json`` for the same arguments.

    Args:
        scenario: path of a scenario file (e.g. ``"scenarios/fixed_mockup.toml"``).
        seed: replaces the scenario's seed (0 ≤ seed < 2**64).
        trials: Monte Carlo trials, at least 1.
        size: ``"full"`` (the thesis' sampling) or ``"ci"`` (reduced, seconds).
        out: when given, the run directory is written there too (summary.json,
            trials.csv, report.md, plots), as ``--out``.

    Raises:
        OSError: the scenario (or a file it names) cannot be read.
        NavtwinError: the scenario is invalid or a study failed.
        TypeError, ValueError: bad arguments.
    """
    if not isinstance(scenario, (str, os.PathLike)):
        raise TypeError(
            f"scenario: expected a path (str or os.PathLike), got {type(scenario).__name__}"
        )
    if seed is not None:
        seed = _count("seed", seed, 0)
        if seed >= 2**64:
            raise ValueError(f"seed: must be below 2**64, got {seed}")
    trials = _count("trials", trials, 1)
    if not isinstance(size, str):
        raise TypeError(f"size: expected 'full' or 'ci', got {type(size).__name__}")
    if size not in ("full", "ci"):
        raise ValueError(f"size: expected 'full' or 'ci', got {size!r}")
    if out is not None and not isinstance(out, (str, os.PathLike)):
        raise TypeError(f"out: expected a path, got {type(out).__name__}")
    raw = _native.run_scenario_raw(
        os.fspath(scenario), seed, trials, size, None if out is None else os.fspath(out)
    )
    return Result(raw)
