"""The robot profile: one switch (``robot_profile``, ``--robot``) sets the plant, the input set the controller plans
in, the response it predicts and the LiDAR driver together; a scenario whose controller models another robot than
its plant is refused before any work starts, unless it is a mismatch study."""

import importlib.util
import json
from pathlib import Path

import pytest

from drake_mpccbf.cli import check_arguments, parse_arguments
from drake_mpccbf.config import ScenarioError, load_scenario, robot_profiles
from drake_mpccbf.robot.model import matched_response, wheel_limit_speed

pytestmark = pytest.mark.fast


def test_the_burger_profile_sets_every_part_of_the_robot():
    ideal, burger = load_scenario("paper-dynamic"), load_scenario("paper-dynamic", robot="burger")
    assert (ideal.robot_profile, ideal.plant.model, ideal.controller.response) == (
        "ideal",
        "ideal",
        matched_response(ideal.plant),
    )
    assert burger.robot_profile == "burger" and burger.plant.model == "turtlebot3"
    assert burger.plant.lidar_driver == "ld08"  # an LDS-02 read the ros way never places a scan
    assert burger.robot.wheel_speed_max == pytest.approx(wheel_limit_speed(burger.plant), abs=5e-5)
    assert burger.controller.response == matched_response(burger.plant)  # robots.yaml agrees with the model
    assert burger.planner.turn_in_place and not ideal.planner.turn_in_place  # the ideal robot keeps the paper's law
    assert burger.planner.pass_behind_movers and not ideal.planner.pass_behind_movers
    assert burger.planner.approach_speed_min == 0.05 and ideal.planner.approach_speed_min == 0.0
    # Everything else is the scenario's.
    assert burger.obstacles == ideal.obstacles and burger.goal == ideal.goal and burger.controller.horizon == 8


def test_the_burger_profile_finds_its_kernel_tables():
    from drake_mpccbf.viability.kernel import barrier_tables

    burger = load_scenario("paper-dynamic", robot="burger")
    tables = barrier_tables(burger.controller, burger.robot)
    assert tables is not None and tables.spec.input_vertices == tuple(map(tuple, burger.robot.input_vertices()))


def test_a_scenario_key_and_a_later_override_choose_the_profile(tmp_path):
    path = tmp_path / "mine.yaml"
    path.write_text("robot_profile: burger\nstart: {x: 0, y: 0}\ngoal: {x: 1, y: 1}\nobstacles: []\n")
    assert load_scenario(str(path)).plant.model == "turtlebot3"
    assert load_scenario(str(path), robot="ideal").plant.model == "ideal"
    # The profile lies under the scenario's own keys: they still change what the profile does not pin.
    fitted = load_scenario(str(path), overrides=["plant.wheel_lag_s=0.12", "controller.response.lag_s=0.12"])
    assert fitted.plant.wheel_lag_s == fitted.controller.response.lag_s == 0.12


@pytest.mark.parametrize(
    ("overrides", "key"),
    [
        (["plant.model=turtlebot3"], "'plant.model' is turtlebot3, but robot_profile 'ideal'"),  # the ideal box
        (["robot_profile=burger", "robot.wheel_speed_max=.inf"], "'robot.wheel_speed_max' must be at most"),
        (["robot_profile=burger", "controller.response.lag_s=0.0"], "'controller.response.lag_s' must be"),
        (["robot_profile=burger", "controller.response.bound_error=false"], "'controller.response.bound_error'"),
        (["robot_profile=burger", "plant.wheel_lag_s=0.2"], "'controller.response.lag_s' must be the plant's"),
        (["controller.response.lag_s=0.1"], "the ideal plant answers at once"),
    ],
)
def test_a_controller_that_models_another_robot_is_refused(overrides, key):
    with pytest.raises(ScenarioError, match="mismatch_study: true") as error:
        load_scenario("paper-static", overrides=overrides)
    assert key in str(error.value)
    study = load_scenario("paper-static", overrides=["mismatch_study=true", *overrides])
    assert study.mismatch_study


def test_a_driver_the_plant_does_not_have_is_refused():
    with pytest.raises(ScenarioError, match="'plant.lidar_driver' 'ld08' is modelled by the turtlebot3 plant only"):
        load_scenario("paper-static", overrides=["plant.lidar_driver=ld08"])
    with pytest.raises(ScenarioError, match="'robot_profile' must be one of ideal, burger, got 'waffle'"):
        load_scenario("paper-static", robot="waffle")


def test_the_hardware_verbs_drive_the_burger_unless_told(tmp_path):
    for argv in (
        ["hil", "--scenario", "paper-static", "--out", str(tmp_path / "hil")],
        ["turtlebot3-emulator", "--scenario", "paper-static"],
        ["fit-plant", "run.mcap"],
    ):
        assert parse_arguments(argv).set == ["robot_profile=burger"], argv
        assert parse_arguments([*argv, "--robot", "ideal", "--set", "goal_tolerance=0.1"]).set == [
            "robot_profile=ideal",
            "goal_tolerance=0.1",
        ]
    # simulate, verify and compare run the scenario's robot, the paper's unless the scenario says otherwise.
    assert parse_arguments(["simulate", "--scenario", "paper-static", "--out", "x"]).set == []
    assert parse_arguments(["compare", "--out", "x", "--robot", "burger"]).set == ["robot_profile=burger"]


def test_hil_vs_sim_runs_one_robot_on_both_sides(tmp_path):
    # benchmarks/hil_vs_sim.py gives simulate, the emulator and hil the same --set overrides per plant. Its
    # "ideal" plant passed none, so simulate ran the ideal robot and hil and the emulator their default, the
    # Burger: 58-96 cm of "deviation" that was two robots.
    spec = importlib.util.spec_from_file_location("hil_vs_sim", Path(__file__).parents[1] / "benchmarks/hil_vs_sim.py")
    benchmark = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(benchmark)
    for plant, overrides in benchmark.PLANTS.items():
        sets = [word for o in overrides for word in ("--set", o)]
        simulated = load_scenario("paper-static", overrides=overrides)
        for argv in (
            ["hil", "--scenario", "paper-static", "--out", str(tmp_path)],
            ["turtlebot3-emulator", "--scenario", "paper-static"],
        ):
            wired = load_scenario("paper-static", overrides=parse_arguments([*argv, *sets]).set)
            assert (wired.robot_profile, wired.plant.model) == (simulated.robot_profile, simulated.plant.model), plant


def test_a_mismatch_on_the_command_line_exits_before_any_work(tmp_path, capsys):
    out = tmp_path / "run"
    argv = ["simulate", "--scenario", "paper-static", "--out", str(out), "--set", "plant.model=turtlebot3"]
    assert check_arguments(argv) == 2
    assert "--set: 'plant.model' is turtlebot3" in capsys.readouterr().err and not out.exists()
    assert check_arguments([*argv[:-2], "--robot", "burger"]) == 0


def test_show_scenario_prints_the_profile(capsys):
    from drake_mpccbf.cli import main

    assert main(["show-scenario", "paper-static", "--robot", "burger"]) == 0
    text = capsys.readouterr().out
    assert "robot_profile: burger" in text and "lidar_driver: ld08" in text and "wheel_speed_max: 0.2097" in text


def test_every_profile_is_a_valid_delta_with_a_description():
    for profile in robot_profiles().values():
        assert profile.about and load_scenario("paper-static", robot=profile.name).robot_profile == profile.name


def test_the_run_summary_says_which_robot_ran(tmp_path):
    from drake_mpccbf.cli import main

    out = tmp_path / "run"
    argv = ["simulate", "--scenario", "paper-static", "--robot", "burger", "--set", "time_limit_s=0.3"]
    main([*argv, "--out", str(out), "--no-figures", "--quiet"])
    summary = json.loads((out / "summary.json").read_text())
    assert (summary["robot_profile"], summary["plant"], summary["mismatch_study"]) == ("burger", "turtlebot3", False)
    assert "robot_profile: burger" in (out / "scenario.yaml").read_text()
