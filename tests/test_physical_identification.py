"""The paper's identification experiment on EHA-Physical-v1 at the env's noise, and
the calibration script that writes docs/PHYSICAL.md's measured tables."""

from __future__ import annotations

import importlib.util
import math
import re
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

from baselines.identification import identify_offline_model
from eha_gym.core.hydraulics import HydraulicParams

ROOT = Path(__file__).resolve().parents[1]
NOM = HydraulicParams()


def _poles(model) -> np.ndarray:
    r = np.roots(model.A)
    return r[np.argsort(-r.real)]


def test_offline_iv_model_has_the_rigs_three_real_poles_over_seeds() -> None:
    """The default offline model (IV, order 3) on seeds 0-9 at 50 um noise: three
    real positive poles, the integrator in [0.99, 1.002], the valve's within 0.04
    of exp(-dt/tau_v) and the fastest in [0, 0.4] (by hand exp(-dt/tau_f) = 0.103,
    0.124 noise-free with the hydraulic mode's lag). Least squares on the same data
    is biased by the white noise: its third pole is negative on every seed."""
    valve = math.exp(-0.05 / NOM.valve_time_constant)
    for seed in range(10):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            iv = _poles(identify_offline_model(seed=seed))
            ls = _poles(identify_offline_model(seed=seed, method="arx"))
        assert np.all(np.abs(iv.imag) < 1e-9), (seed, iv)
        slow, middle, fast = iv.real
        assert 0.99 <= slow <= 1.002, (seed, iv)
        assert abs(middle - valve) < 0.04, (seed, iv)
        assert 0.0 <= fast <= 0.4, (seed, iv)
        assert ls.real[2] < 0.0, (seed, ls)


def _script():
    spec = importlib.util.spec_from_file_location(
        "calibrate_physical", ROOT / "scripts" / "calibrate_physical.py"
    )
    mod = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("calibrate_physical", mod)  # (its dataclass needs it)
    spec.loader.exec_module(mod)
    return mod


def test_the_script_rewrites_only_its_marked_sections(tmp_path, capsys) -> None:
    """--quick writes Table 1 and the poles between their markers, nothing else."""
    doc = tmp_path / "doc.md"
    doc.write_text(
        "intro\n<!-- calibrate_physical: table1 -->\nold\n"
        "<!-- /calibrate_physical: table1 -->\nmiddle\n"
        "<!-- calibrate_physical: poles -->\n<!-- /calibrate_physical: poles -->\nend"
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        assert _script().main(["--quick", "--doc", str(doc)]) == 0
    capsys.readouterr()
    text = doc.read_text()
    assert text.startswith("intro\n<!-- calibrate_physical: table1 -->\nSeeds 0/1")
    assert "old" not in text and "\nmiddle\n" in text and text.endswith("end")
    poles = text.split("<!-- calibrate_physical: poles -->\n")[1]
    assert poles.startswith("| model | poles |")
    assert "| IV, seeds 0-9 (10/10 real) |" in poles


def test_physical_md_holds_every_section_the_script_writes() -> None:
    text = (ROOT / "docs" / "PHYSICAL.md").read_text()
    for name in ("table1", "poles", "sweep", "families", "severities"):
        assert re.search(
            rf"<!-- calibrate_physical: {name} -->\n.+?"
            rf"<!-- /calibrate_physical: {name} -->",
            text,
            re.S,
        ), name


def test_input_offset_recovers_a_known_offset() -> None:
    """Data of an ARX model driven by u - u0 (noise-free, built with lfilter): the
    offset is -c0 / B(1) of the fit with an intercept, u0 exactly."""
    from scipy.signal import lfilter

    from baselines.identification.rig_tables import input_offset

    rng = np.random.default_rng(3)
    u = np.repeat(rng.choice([-2.0, 2.0], 500), 2)
    A = np.poly([0.999, 0.37, 0.12])  # the rig's poles, just inside the circle
    B = [0.0, 0.004, -0.002, 0.0005]
    y = lfilter(B, A, u - 0.1234)
    assert input_offset(y, u) == pytest.approx(0.1234, rel=1e-9)
