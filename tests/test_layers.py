"""The layer map of pyproject.toml ([tool.importlinter], drawn in docs/design/architecture.md) holds."""

import pathlib
import shutil
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]


def _lint_imports(config: pathlib.Path) -> subprocess.CompletedProcess:
    command = shutil.which("lint-imports", path=str(pathlib.Path(sys.executable).parent))
    assert command, "lint-imports is missing: pip install -e '.[test]'"
    return subprocess.run(
        [command, "--config", str(config), "--no-cache"], cwd=ROOT, capture_output=True, text=True, timeout=120
    )


def test_no_import_runs_against_the_layer_map():
    result = _lint_imports(ROOT / "pyproject.toml")
    assert result.returncode == 0, result.stdout + result.stderr
    assert "3 kept, 0 broken" in result.stdout


def test_the_layer_map_catches_an_import_back_up(tmp_path):
    """The same contract with two layers swapped must fail: the check is not vacuous."""
    text = (ROOT / "pyproject.toml").read_text()
    swapped = text.replace('    "runs | diagram",\n    "systems",\n', '    "systems",\n    "runs | diagram",\n')
    if swapped == text:
        pytest.fail("the layer map in pyproject.toml changed: update this test's swap")
    config = tmp_path / "pyproject.toml"
    config.write_text(swapped)
    result = _lint_imports(config)
    assert result.returncode != 0 and "drake_mpccbf.diagram -> drake_mpccbf.systems" in result.stdout, result.stdout


def test_the_plant_contract_catches_a_controller_import(tmp_path):
    """The controller's forbidden modules widened to the robot's model, which it does import, must fail."""
    text = (ROOT / "pyproject.toml").read_text()
    widened = text.replace(
        'forbidden_modules = ["drake_mpccbf.robot.plant"]',
        'forbidden_modules = ["drake_mpccbf.robot.plant", "drake_mpccbf.robot.model"]',
    )
    if widened == text:
        pytest.fail("the plant contract in pyproject.toml changed: update this test's widening")
    config = tmp_path / "pyproject.toml"
    config.write_text(widened)
    result = _lint_imports(config)
    assert result.returncode != 0 and "drake_mpccbf.control.policy -> drake_mpccbf.robot.model" in result.stdout, (
        result.stdout
    )


def test_the_plant_contract_counts_imports_through_other_modules(tmp_path):
    """The controller reaches robot.plant_config only through config.schema and robot.model: forbidding it must
    fail, so an import of the simulator by way of another module is caught too."""
    text = (ROOT / "pyproject.toml").read_text()
    moved = text.replace(
        'forbidden_modules = ["drake_mpccbf.robot.plant"]', 'forbidden_modules = ["drake_mpccbf.robot.plant_config"]'
    )
    if moved == text:
        pytest.fail("the plant contract in pyproject.toml changed: update this test's replacement")
    config = tmp_path / "pyproject.toml"
    config.write_text(moved)
    result = _lint_imports(config)
    assert result.returncode != 0, result.stdout
    assert "drake_mpccbf.config.schema -> drake_mpccbf.robot.plant_config" in result.stdout, result.stdout
