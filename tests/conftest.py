"""Shared fixtures. Reference data live outside the repository, in ../shared/data (see its
README for licenses); tests that need them skip with a reason when the folder is absent.
Set NOISEFIT_SHARED_DATA to point elsewhere."""

import os
from pathlib import Path

import matplotlib
import pytest

matplotlib.use("Agg")

import noisefit  # noqa: E402,F401  (turns on float64 in JAX before any test builds arrays)

_DEFAULT = Path(__file__).resolve().parents[1].parent / "shared" / "data"


def shared_data_path() -> Path | None:
    path = Path(os.environ.get("NOISEFIT_SHARED_DATA", _DEFAULT))
    return path if path.is_dir() else None


@pytest.fixture(scope="session")
def shared_data() -> Path:
    path = shared_data_path()
    if path is None:
        looked = os.environ.get("NOISEFIT_SHARED_DATA", _DEFAULT)
        pytest.skip(f"reference data folder not found at {looked} (a plain clone has no "
                    "../shared; set NOISEFIT_SHARED_DATA to its data folder to run this test)")
    return path
