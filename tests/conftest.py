"""Test configuration: hypothesis runs the same examples on every run, so that a
failure seen in CI is reproducible (set HYPOTHESIS_PROFILE=explore to search anew)."""

import os

from hypothesis import settings

settings.register_profile("ci", derandomize=True, deadline=None)
settings.register_profile("explore", derandomize=False, deadline=None)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))
