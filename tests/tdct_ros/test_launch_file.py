"""tdct.launch.py evaluated with small stand-ins for ``launch``/``launch_ros`` (not on PyPI).

The stand-ins do what the real classes do with this file's arguments: ``LaunchConfiguration``
reads the argument, ``IfElseSubstitution``/``IfCondition`` take "true"/"false" (launch's
bool parsing), ``DeclareLaunchArgument`` checks ``choices``, and a ``Node`` starts
``get_package_prefix(package)/lib/<package>/<executable>`` (launch_ros'
ExecutableInPackage). What it checks is what breaks a launch: an executable ``ros2 run``
cannot find, a node name or namespace off the contract or off the parameter file, a
parameter file the package does not install, the wrong file for ``simulate``, a node the
bringup starts and the launch file does not.
"""

from __future__ import annotations

import importlib.util
import sys
import types
from pathlib import Path

import pytest
import yaml

from .package_files import data_files, setup_module

ROOT = Path(__file__).resolve().parents[2]
LAUNCH = ROOT / "tdct_ros" / "launch" / "tdct.launch.py"
PREFIX = Path(sys.prefix)
SHARE = PREFIX / "share" / "tdct_ros"


def _value(sub, args: dict[str, str]) -> str:
    if isinstance(sub, str):
        return sub
    return sub.perform(args)


def _bool(text: str) -> bool:
    lowered = text.lower()
    if lowered in ("true", "1"):
        return True
    if lowered in ("false", "0"):
        return False
    raise ValueError(f"not a boolean: {text!r}")


class LaunchConfiguration:
    def __init__(self, name: str) -> None:
        self.name = name

    def perform(self, args: dict[str, str]) -> str:
        return args[self.name]  # KeyError = an argument used but not declared


class IfElseSubstitution:
    def __init__(self, condition, if_value="", else_value="") -> None:
        self.condition, self.if_value, self.else_value = condition, if_value, else_value

    def perform(self, args: dict[str, str]) -> str:
        chosen = self.if_value if _bool(_value(self.condition, args)) else self.else_value
        return _value(chosen, args)


class IfCondition:
    def __init__(self, expression) -> None:
        self.expression = expression

    def evaluate(self, args: dict[str, str]) -> bool:
        return _bool(_value(self.expression, args))


class DeclareLaunchArgument:
    def __init__(self, name: str, *, default_value=None, description="", choices=None) -> None:
        self.name, self.default_value, self.choices = name, default_value, choices


class SetEnvironmentVariable:
    def __init__(self, name, value) -> None:
        self.name, self.value = name, value


class Node:
    def __init__(self, *, package, executable, name=None, namespace=None, parameters=(),
                 arguments=(), output="log", condition=None) -> None:
        self.package, self.executable, self.name = package, executable, name
        self.namespace, self.parameters, self.arguments = namespace, list(parameters), arguments
        self.condition = condition


class LaunchDescription:
    def __init__(self, entities) -> None:
        self.entities = list(entities)


def launch(**cli: str) -> list[dict]:
    """The processes `ros2 launch tdct_ros tdct.launch.py k:=v ...` would start."""
    return _launch(cli)[0]


def launch_environment(**cli: str) -> dict[str, str]:
    """The environment variables it sets for them (SetEnvironmentVariable, before any node)."""
    return _launch(cli)[1]


def _launch(cli: dict[str, str]) -> tuple[list[dict], dict[str, str]]:
    fakes = {
        "launch": {"LaunchDescription": LaunchDescription},
        "launch.actions": {"DeclareLaunchArgument": DeclareLaunchArgument,
                           "SetEnvironmentVariable": SetEnvironmentVariable},
        "launch.conditions": {"IfCondition": IfCondition},
        "launch.substitutions": {"LaunchConfiguration": LaunchConfiguration,
                                 "IfElseSubstitution": IfElseSubstitution},
        "launch_ros": {},
        "launch_ros.actions": {"Node": Node},
    }
    saved = {name: sys.modules.get(name) for name in fakes}
    try:
        sys.modules.update({n: types.SimpleNamespace(**a) for n, a in fakes.items()})
        spec = importlib.util.spec_from_file_location("tdct_launch", LAUNCH)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        desc = module.generate_launch_description()
    finally:
        for name, mod in saved.items():
            if mod is None:
                sys.modules.pop(name, None)
            else:
                sys.modules[name] = mod
    args: dict[str, str] = {}
    declared = [e for e in desc.entities if isinstance(e, DeclareLaunchArgument)]
    assert not set(cli) - {d.name for d in declared}, "unknown launch argument"
    for d in declared:  # in order, as launch does: a default may use earlier arguments
        value = cli[d.name] if d.name in cli else _value(d.default_value, args)
        if d.choices is not None:
            assert value in d.choices, f"{d.name}:={value} not in {d.choices}"
        args[d.name] = value
    started, environment = [], {}
    for e in desc.entities:
        if isinstance(e, SetEnvironmentVariable):
            assert not started, "an environment variable set after a node started"
            environment[_value(e.name, args)] = _value(e.value, args)
        if not isinstance(e, Node) or (e.condition and not e.condition.evaluate(args)):
            continue
        params = [_value(p, args) if not isinstance(p, dict)
                  else {k: _value(v, args) for k, v in p.items()} for p in e.parameters]
        started.append({"package": e.package, "executable": e.executable, "name": e.name,
                        "namespace": e.namespace, "params": params,
                        "arguments": [_value(a, args) for a in e.arguments]})
    return started, environment


def _suite(started: list[dict]) -> list[dict]:
    return [n for n in started if n["package"] == "tdct_ros"]


@pytest.mark.parametrize(("cli", "config"), [({"simulate": "true"}, "sim.yaml"),
                                             ({"simulate": "false"}, "rig.yaml"),
                                             ({}, "rig.yaml")])
def test_simulate_picks_the_parameter_file_and_every_driver_follows(cli, config):
    nodes = _suite(launch(**cli))
    simulate = cli.get("simulate", "false")
    for n in nodes:
        assert n["params"][0] == str(SHARE / "config" / config), n
        flags = [p["simulate"] for p in n["params"][1:] if "simulate" in p]
        if n["executable"].endswith("_driver_node") or n["executable"] in (
                "force_sensor_node", "fbgs_node"):
            assert flags == [simulate], n
    # the parameter file is installed (setup.py's data files, in the venv as on a rig) and
    # every section of it is read by a node this launch starts, under the same name
    assert f"share/tdct_ros/config/{config}" in data_files()
    sections = yaml.safe_load((SHARE / "config" / config).read_text())
    launched = {f"/{n['namespace']}/{n['name']}" for n in nodes}
    assert set(sections) <= launched, (
        f"{config} sections no launched node reads: {set(sections) - launched} "
        "(add a row to NODES in tdct.launch.py)")
    for section, body in sections.items():
        if "simulate" in body["ros__parameters"]:
            assert body["ros__parameters"]["simulate"] == (config == "sim.yaml"), section


def test_every_executable_is_where_ros2_run_finds_it_under_its_contract_name():
    nodes = _suite(launch(simulate="true"))
    contract = {"model": "model_node", "tendon_driver": "tendon_driver_node",
                "insertion_driver": "insertion_driver_node", "force_sensor": "force_sensor_node",
                "fbgs": "fbgs_node", "recorder": "recorder_node"}
    assert contract.items() <= {n["name"]: n["executable"] for n in nodes}.items()
    for n in nodes:
        assert n["namespace"] == "tdct"
        assert n["executable"] in setup_module().NODES
        exe = PREFIX / "lib" / "tdct_ros" / n["executable"]
        assert exe.is_file(), f"{exe} missing: run scripts/bootstrap"


@pytest.mark.parametrize("simulate", ["true", "false"])
def test_the_launch_file_starts_what_the_bringup_starts(simulate):
    from tdct_ros import bringup

    nodes = _suite(launch(simulate=simulate))
    expected = [entry[0] for entry in bringup.NODES]
    if simulate == "true":
        expected += list(getattr(bringup, "SIM_NODES", ()))
    assert sorted(n["executable"] for n in nodes) == sorted(expected)
    for exe, takes_sim, *_ in bringup.NODES:
        node = next(n for n in nodes if n["executable"] == exe)
        assert any("simulate" in p for p in node["params"][1:]) == takes_sim, exe


def test_record_false_leaves_the_recorder_out():
    names = {n["name"] for n in launch(simulate="true", record="false")}
    assert "recorder" not in names and "model" in names


def test_rviz_true_starts_rviz2_with_the_installed_config():
    assert not [n for n in launch() if n["package"] == "rviz2"]
    (rviz,) = [n for n in launch(rviz="true") if n["package"] == "rviz2"]
    assert rviz["executable"] == "rviz2"
    config = Path(rviz["arguments"][rviz["arguments"].index("-d") + 1])
    assert config == SHARE / "rviz" / "tdct.rviz"
    assert "share/tdct_ros/rviz/tdct.rviz" in data_files()
    assert config.is_file()


def test_a_bad_switch_is_refused():
    with pytest.raises(AssertionError, match="not in"):
        launch(simulate="yes")


def test_the_nodes_get_bringup_s_dds_profile_unless_the_lab_names_its_own(monkeypatch):
    from tdct_ros import bringup

    for name in bringup.PROFILE_FILE_ENVS:
        monkeypatch.delenv(name, raising=False)
    profile = SHARE / "config" / "fastdds_startup.xml"
    assert launch_environment(simulate="true") == {
        name: str(profile) for name in bringup.PROFILE_FILE_ENVS}
    assert profile.is_file() and "share/tdct_ros/config/fastdds_startup.xml" in data_files()
    monkeypatch.setenv(bringup.PROFILE_FILE_ENVS[0], "/lab/own.xml")
    assert launch_environment(simulate="true") == {}
