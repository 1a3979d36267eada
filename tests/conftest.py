"""Test configuration: hypothesis runs the same examples on every run, so that a
failure seen in CI is reproducible (set HYPOTHESIS_PROFILE=explore to search anew)."""

import os

import pytest
from hypothesis import settings

settings.register_profile("ci", derandomize=True, deadline=None)
settings.register_profile("explore", derandomize=False, deadline=None)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))


@pytest.fixture(params=["numba", "numpy"])
def kernel(request, monkeypatch):
    """The physical rigs' batch kernels in turn: compiled (numba, which the test extra
    installs, so CI runs it) and numpy (``EHA_GYM_NUMBA=0``)."""
    from eha_gym.core import compiled

    if request.param == "numba":
        pytest.importorskip("numba")
    monkeypatch.setenv(compiled.ENV_VAR, "1" if request.param == "numba" else "0")
    assert compiled.enabled() == (request.param == "numba")
    return request.param


@pytest.fixture
def numpy_kernel(monkeypatch):
    """The numpy batch kernels (a test of their own code paths)."""
    from eha_gym.core import compiled

    monkeypatch.setenv(compiled.ENV_VAR, "0")
