"""The schema explains every parameter; the guide's table and show-scenario's comments are made from it."""

import dataclasses as dc
from pathlib import Path

import pytest
import yaml

from drake_mpccbf.config import ControllerConfig, PlantConfig, load_scenario, parse_scenario, shipped_scenarios
from drake_mpccbf.config.parameters import (
    BEGIN,
    END,
    commented_scenario,
    explanations,
    parameters,
    with_parameter_table,
)

GUIDE = Path(__file__).parents[1] / "docs" / "guide" / "scenarios.md"


def test_the_guides_parameter_table_is_the_schemas():
    text = GUIDE.read_text()
    assert BEGIN in text and END in text
    assert with_parameter_table(text) == text, (
        "docs/guide/scenarios.md's parameter table is stale: python -m drake_mpccbf.config.parameters "
        "docs/guide/scenarios.md"
    )


def test_every_parameter_is_explained():
    rows = parameters()
    keys = [row.key for row in rows]
    assert len(keys) == len(set(keys)) > 100
    assert {
        "controller.sqp.iterations",
        "controller.response.lag_s",
        "plant.lidar_driver",
        "obstacles.<i>.radius",
    } <= set(keys)
    assert not [row.key for row in rows if not row.explanation.summary]
    sections = {row.key for row in rows if row.section}
    assert sections == set(
        "robot plant controller controller.sqp controller.cbf_qp controller.response planner "
        "workspace lidar estimator sensor_health start goal".split()
    )


def test_a_fields_comment_gives_its_summary_and_unit_and_the_lines_above_its_detail():
    controller = explanations(ControllerConfig)
    assert controller["dt"].summary == "sample period (the paper's)" and controller["dt"].unit == "s"
    assert controller["dt"].detail.startswith("The one period of the loop: the controller samples")
    assert controller["horizon"].unit == "" and controller["state_weights"].detail.startswith("The weights are")
    assert explanations(PlantConfig)["velocity_limit"].unit == "0.229 rpm"
    row = {row.key: row for row in parameters()}["controller.barrier"]
    assert row.default == "viability" and "drake-mpccbf kernels" in row.explanation.text()


def test_the_table_needs_its_markers():
    with pytest.raises(ValueError, match="markers"):
        with_parameter_table("# a page without the table\n")
    assert with_parameter_table(f"before\n{BEGIN}\nold rows\n{END}\nafter\n").count("| `controller.dt` |") == 1


@pytest.mark.parametrize("name", shipped_scenarios())
def test_show_scenario_prints_every_key_explained_and_loads_back(name):
    scenario = load_scenario(name, overrides=["walls=[{points: [[1, -0.5], [1, 0.5]]}]"])
    text = commented_scenario(scenario)
    assert parse_scenario(text) == scenario
    lines = text.splitlines()
    assert "  dt: 0.1  # sample period (the paper's) [s]" in lines
    assert (
        "controller:  # The MPC-CBF's tuning, eq. (20)-(26) of the paper: the cost's weights, the DCBF, the "
        "solver." in lines
    )
    assert all("  # " in line for line in lines)
    assert yaml.safe_load(text)["walls"][0]["points"] == [[1.0, -0.5], [1.0, 0.5]]


def test_show_scenario_of_a_scenario_without_obstacles():
    scenario = dc.replace(load_scenario("paper-static"), obstacles=[])
    text = commented_scenario(scenario)
    assert "obstacles: []  # circles moving at constant velocity" in text.splitlines()
    assert parse_scenario(text) == scenario
