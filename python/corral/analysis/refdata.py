"""Where the analysis' reference data comes from: the one module that knows.

**Shipped** (always there, wherever the package is installed): the thesis' published data
the simulator compiles in (`sim/src/shipped.rs`, from `reference-data/`): the original
condition files (`iniExperimentA.csv`, ... ) and the twelve mean human trajectories of
iniExperimentA trials 6-17. They are read from the extension (`_corral.shipped_*`), never
from a file, so `python -m corral.analysis simerror`, `fit` and `report` need no source
tree. The thesis' numbers they are compared with are constants in the code (`fit.THESIS`,
`aa_overlap.THESIS_CONTRAST`, the figures `simerror` prints).

**Not shipped**: the Unity recordings (`reference-data/recordings/`, 2.6 MB) and the ONNX
models (`models/`). `recordings()` and `models()` find them in the Corral checkout the
package is imported from, if it is one (`scripts/test`, `PYTHONPATH=python`); an installed
package has neither, and the commands that need them say which option to pass
(`aa_overlap --recordings DIR`, `--models DIR`). A path the user gives always wins.
"""

from __future__ import annotations

import io
from functools import cache
from pathlib import Path

import numpy as np
import pandas as pd

CONDITIONS_A = "A"
"""iniExperimentA as the bindings name the shipped file (`_corral.simulate_herder("A", ...)`)."""


def _ext():
    from .. import _corral

    return _corral


@cache
def condition_files() -> dict[str, str]:
    """`{file name: text}` of every shipped condition file."""
    return dict(_ext().shipped_condition_files())


def condition_text(name: str) -> str:
    """The text of a shipped condition file: `iniExperimentA.csv`, `iniExperimentA` or `A`."""
    files = condition_files()
    want = name.removesuffix(".csv")
    for n, text in files.items():
        stem = n.removesuffix(".csv")
        if want in (stem, stem.removeprefix("iniExperiment")):
            return text
    raise KeyError(f"{name}: not a shipped condition file (shipped: {', '.join(files)})")


def conditions(name: str) -> pd.DataFrame:
    """A shipped condition file as `data.load_conditions` reads one (indexed by trial_id)."""
    return pd.read_csv(io.StringIO(condition_text(name))).set_index("trial_id")


@cache
def _mean_texts() -> dict[int, str]:
    return {int(k): v for k, v in _ext().shipped_mean_trajectories().items()}


def mean_trajectory_ids() -> list[int]:
    """The iniExperimentA trials with a shipped mean human trajectory (6-17)."""
    return sorted(_mean_texts())


def mean_trajectories() -> dict[int, np.ndarray]:
    """Every shipped mean human trajectory, (1000, 2) by its iniExperimentA trial id (fresh
    arrays: callers may change them)."""
    from .data import load_mean_trajectory

    return {k: load_mean_trajectory(io.StringIO(v)) for k, v in sorted(_mean_texts().items())}


def checkout() -> Path | None:
    """The Corral source checkout this package is imported from (`python/corral/analysis/`
    inside it), or None for an installed package."""
    root = Path(__file__).resolve().parents[3]
    return root if (root / "reference-data" / "README.md").is_file() and (root / "sim" / "src" / "shipped.rs").is_file() else None


def recordings() -> Path | None:
    """The thesis' Unity recordings (`reference-data/recordings/` of the checkout), or None:
    they are not shipped with the package."""
    root = checkout()
    return root / "reference-data" / "recordings" if root and (root / "reference-data" / "recordings").is_dir() else None


def models() -> Path | None:
    """The checkout's `models/` (the shipped ONNX models and their cards), or None."""
    root = checkout()
    return root / "models" if root and (root / "models").is_dir() else None
