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


@pytest.fixture
def count_compiles():
    """A context manager factory counting XLA compilations through JAX's public
    ``jax.log_compiles`` log (the "Compiling jit(...)" records), as chex's
    assert_max_traces does for traces: ``with count_compiles() as log: ...; len(log)``."""
    import contextlib
    import logging

    import jax

    @contextlib.contextmanager
    def counter():
        records = []
        handler = logging.Handler(logging.DEBUG)
        handler.emit = lambda r: records.append(r) if r.getMessage().startswith("Compiling") else None
        logger = logging.getLogger("jax")
        logger.addHandler(handler)
        try:
            with jax.log_compiles(True):
                yield records
        finally:
            logger.removeHandler(handler)

    return counter


def pytest_collection_modifyitems(config, items):
    """The notebooks (executed by nbmake) are studies of minutes: they run with the slow tests
    (``pytest -m slow``, which CI runs after the fast subset)."""
    for item in items:
        if str(item.fspath).endswith(".ipynb"):
            item.add_marker(pytest.mark.slow)
