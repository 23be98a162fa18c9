import functools

import pytest

from drake_mpccbf.config import load_scenario
from drake_mpccbf.simulation import simulate

# The fast tier, run before a commit with `pytest -m fast -n 2` (under a minute on 2 cores): pure maths, the port
# values and their checks, the configuration, and single systems and solvers; no closed loop, no campaign.
FAST_MODULES = {
    "test_barriers",
    "test_kinematics",
    "test_values",
    "test_robot_model",
    "test_safety_check",
    "test_cbf_qp",
    "test_mpc_nlp",
    "test_reference_planner",
    "test_routing",
    "test_lidar",
    "test_tracker",
    "test_systems",
    "test_config",
    "test_input_checks",
    "test_red_team",
    "test_hardware_wire",
    "test_layers",
}


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Mark the tests of FAST_MODULES ``fast``."""
    for item in items:
        if item.module.__name__.rpartition(".")[2] in FAST_MODULES and not item.get_closest_marker("slow"):
            item.add_marker(pytest.mark.fast)


@functools.cache
def _run(name: str, overrides: tuple[str, ...]):
    return simulate(load_scenario(name, overrides=overrides), name=name)


@pytest.fixture(scope="session")
def run_scenario():
    """simulate(name, overrides) with results cached for the whole session."""
    return lambda name, *overrides: _run(name, tuple(overrides))


@pytest.fixture
def rosidl_stand_ins(monkeypatch):
    """Modules shaped like rosidl's (pkg.msg.T classes with one attribute per field) for every wire type: rclpy's
    message classes, where rclpy cannot be installed."""
    import dataclasses
    import sys
    import types

    from drake_mpccbf.hardware import ros2_messages as msg

    for wire in vars(msg).values():
        if isinstance(wire, type) and dataclasses.is_dataclass(wire) and hasattr(wire, "__idl_typename__"):
            package, _, _, name = wire.__idl_typename__.split("::")
            module = sys.modules.get(f"{package}.msg") or types.ModuleType(f"{package}.msg")
            setattr(
                module,
                name.rstrip("_"),
                type(name.rstrip("_"), (), {"__slots__": [f.name for f in dataclasses.fields(wire)]}),
            )
            monkeypatch.setitem(sys.modules, f"{package}.msg", module)


@pytest.fixture
def loopback_names_only(monkeypatch):
    """Name resolution that knows only this machine's loopback: no test asks a name server, and a generated
    --peer or --scheduler text that happens to be a name or a public address reaches nothing."""
    import socket

    resolve = socket.getaddrinfo

    def getaddrinfo(host, *args, **kwargs):
        if host not in ("localhost", "127.0.0.1"):
            raise socket.gaierror(socket.EAI_NONAME, "Name or service not known")
        return resolve(host, *args, **kwargs)

    monkeypatch.setattr(socket, "getaddrinfo", getaddrinfo)
