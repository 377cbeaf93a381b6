"""Backend registry: config strings to lazily imported classes, simulators for simulate: true."""

from __future__ import annotations

import subprocess
import sys

import pytest

from hw_drivers.errors import ConfigError
from hw_drivers.registry import BACKENDS, SIMULATORS, create, load, start_simulator


def test_axis_backends_are_module_class_strings_that_resolve():
    assert set(BACKENDS["axis"]) >= {"canopen402", "tmcl", "zaber"}
    for backend, target in BACKENDS["axis"].items():
        assert ":" in target
        cls = load("axis", backend)
        assert cls.__name__ == target.split(":")[1]
    for backend in SIMULATORS["axis"]:
        assert backend in BACKENDS["axis"]


def test_unknown_backend_and_kind_are_named():
    with pytest.raises(ConfigError, match="'stepper9000'"):
        create("axis", "stepper9000")
    with pytest.raises(ConfigError, match="'laser'"):
        create("laser", "tmcl")
    with pytest.raises(ConfigError, match="'nope'"):
        start_simulator("axis", "nope")


def test_importing_the_registry_imports_no_device_library():
    code = ("import sys, hw_drivers.registry, hw_drivers.axes; "
            "print(sorted(m for m in ('can', 'canopen', 'serial') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, timeout=30)
    assert out.stdout.strip() == "[]"


@pytest.mark.parametrize("backend", ["canopen402", "tmcl", "zaber"])
def test_start_simulator_points_the_real_driver_at_it(backend, axis_config):
    with start_simulator("axis", backend, **axis_config) as sim:
        assert sim.config["screw_lead"] == axis_config["screw_lead"]
        with create("axis", backend, **sim.config) as axis:
            axis.enable()
            axis.move_to(0.001, wait=True)
            assert axis.read_state().position == pytest.approx(0.001, abs=1e-6)
        sim.close()
    sim.close()


def test_bad_config_reaches_simulator_start_as_config_error(axis_config):
    with pytest.raises(ConfigError, match="screw_lead"):
        start_simulator("axis", "tmcl", **{**axis_config, "screw_lead": 0})
