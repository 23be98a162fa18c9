"""Property: every argument list either passes the checks of its command or exits 2 with one line naming the
option or key; never a traceback, never another exit code. Only argument parsing and each command's prepare
step run (``check_arguments``), not the work."""

import json
import os
import socket
from pathlib import Path

from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from drake_mpccbf.cli import build_parser, check_arguments
from drake_mpccbf.runs.folder import RUN_ARTEFACTS, VERIFY_ARTEFACTS

GOOD_COUNTEREXAMPLE = {"scenario": "paper-static", "overrides": [], "state": [0.5, -0.5, 0.1], "margin": 0.2}


def _layout(root: Path) -> dict[str, str]:
    """Files and folders the generated paths point at, (re)made before every example; name -> path."""
    (root / "dir").mkdir(parents=True, exist_ok=True)
    (root / "file").write_text("a file\n")
    previous = root / "previous-run"
    previous.mkdir(exist_ok=True)
    for name in (*RUN_ARTEFACTS[:3], *VERIFY_ARTEFACTS, "comparison.csv", "run.mcap"):
        (previous / name).write_text("old\n")
    (root / "binary.yaml").write_bytes(b"\x00\xff\xfe\x80")
    (root / "broken.yaml").write_text("controller: [\n")
    (root / "scenario.yaml").write_text(
        "description: a copy\nstart: {x: 0.0, y: 0.0, theta: 0.0}\ngoal: {x: 3.0, y: 3.0, theta: 0.0}\n"
        "controller:\n  horizon: 5\n"
    )
    inputs = {
        "good.json": json.dumps([GOOD_COUNTEREXAMPLE, GOOD_COUNTEREXAMPLE]),
        "lenient.json": '[{"scenario": "paper-static", "overrides": [], "state": [0, 0, 0], "margin": Infinity}]',
        "corrupt.json": "[{",
        "empty.json": "",
        "empty-list.json": "[]",
        "mapping.json": json.dumps(GOOD_COUNTEREXAMPLE),
        "numbers.json": "[1, 2, 3]",
        "missing-key.json": json.dumps([{"scenario": "paper-static", "state": [0, 0, 0]}]),
        "bad-state.json": json.dumps([{**GOOD_COUNTEREXAMPLE, "state": [1e400, 0, 0]}]).replace("Infinity", "1e400"),
        "huge-state.json": '[{"scenario": "paper-static", "overrides": [], "state": [' + "9" * 400 + ", 0, 0]}]",
        "bad-scenario.json": json.dumps([{**GOOD_COUNTEREXAMPLE, "scenario": "nowhere"}]),
        "bad-override.json": json.dumps([{**GOOD_COUNTEREXAMPLE, "overrides": ["controller.horizon=0"]}]),
    }
    for name, text in inputs.items():
        (root / name).write_text(text)
    (root / "binary.json").write_bytes(b"\xff\xfe\x00[")
    return {
        "dir": str(root / "dir"),
        "file": str(root / "file"),
        "under-file": str(root / "file" / "sub"),
        "previous-run": str(previous),
        **{name: str(root / name) for name in [*inputs, "binary.json", "binary.yaml", "broken.yaml", "scenario.yaml"]},
    }


NAMES = [
    "dir",
    "file",
    "under-file",
    "previous-run",
    "good.json",
    "lenient.json",
    "corrupt.json",
    "empty.json",
    "empty-list.json",
    "mapping.json",
    "numbers.json",
    "missing-key.json",
    "bad-state.json",
    "huge-state.json",
    "bad-scenario.json",
    "bad-override.json",
    "binary.json",
    "binary.yaml",
    "broken.yaml",
    "scenario.yaml",
]

# A generated path is a laid-out one (by name, made absolute in the test), or one relative name in the working
# folder (the test's tmp folder): never a slash, so nothing is created outside it.
relative_names = st.text(
    st.characters(blacklist_characters="/\\", blacklist_categories=("Cs",)), min_size=0, max_size=12
).filter(lambda s: s not in (".", ".."))
paths = st.one_of(
    st.sampled_from(["dir", "previous-run", "good.json", "lenient.json"]).map(lambda name: ("laid", name)),
    st.sampled_from(NAMES).map(lambda name: ("laid", name)),
    relative_names.map(lambda s: ("raw", s)),
)
texts = st.text(st.characters(blacklist_categories=("Cs",)), max_size=20)
ints = st.one_of(
    st.integers(-3, 3),
    st.integers(),
    st.sampled_from([0, -1, 1, 65535, 65536, 2**31, 2**63, -(2**63), 10**30]),
).map(str)
floats = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.sampled_from(["nan", "inf", "-inf", "NaN", "Infinity", "0", "-0.0", "1e400", "0.5", "1", "1.0000001"]),
)
numbers = lambda kind: st.one_of(kind, kind, kind, texts)  # noqa: E731  (mostly numbers, some text)
scenarios = st.one_of(
    st.just(("raw", "paper-static")),
    st.sampled_from(["paper-static", "paper-dynamic-walled", "crowded", "unknown", "", "x.yaml"]).map(
        lambda s: ("raw", s)
    ),
    st.sampled_from(["binary.yaml", "broken.yaml", "scenario.yaml", "dir", "file"]).map(lambda s: ("laid", s)),
    texts.map(lambda s: ("raw", s)),
)
overrides = st.one_of(
    st.sampled_from(["controller.horizon=12", "time_limit_s=3", "perception=lidar"]),
    st.sampled_from(
        [
            "controller.horizon=0",
            "controller.horizon=12",
            "time_limit_s=.nan",
            "controller.dt=-1",
            "controller.dt=[",
            "perception=oracle",
            "obstacles=[]",
            "obstacles.7.radius=0.2",
            "obstacles.0.radius=.inf",
            "lidar.dropout_probability=2",
            "workspace=3",
            "=",
            "no-equals",
            "controller=!!python/object:os.system",
            "description=" + "x" * 200,
        ]
    ),
    texts,
)
dds = st.one_of(st.sampled_from(["lo", "eth0", "", "a b", '<x">', "192.168.1.2"]), texts)

FLAG = None  # an option without a value
COMMANDS = {
    "simulate": {
        "--scenario": scenarios,
        "--out": paths,
        "--set": overrides,
        "--no-figures": FLAG,
        "--bag": FLAG,
        "--meshcat": FLAG,
        "--meshcat-port": numbers(ints),
        "--quiet": FLAG,
        "--force": FLAG,
    },
    "verify": {
        "--scenario": scenarios,
        "--out": paths,
        "--set": overrides,
        "--samples": numbers(ints),
        "--rollouts": numbers(ints),
        "--rollout-s": numbers(floats),
        "--stability-samples": numbers(ints),
        "--seed": numbers(ints),
        "--workers": numbers(ints),
        "--quiet": FLAG,
        "--force": FLAG,
    },
    "compare": {
        "--out": paths,
        "--scenarios-per-family": numbers(ints),
        "--family": st.one_of(st.sampled_from(["static", "crossing", "head_on", "fast", "diagonal", ""]), texts),
        "--perception": st.one_of(st.sampled_from(["oracle", "lidar", "sonar"]), texts),
        "--seed": numbers(ints),
        "--workers": numbers(ints),
        "--scheduler": st.one_of(st.just(""), texts),
        "--quiet": FLAG,
        "--force": FLAG,
    },
    "replay": {"counterexamples": paths, "--index": numbers(ints)},
    "fit-plant": {"bag": paths, "--scenario": scenarios, "--set": overrides},
    "show-scenario": {"scenario": scenarios, "--set": overrides},
    "turtlebot3-emulator": {
        "--scenario": scenarios,
        "--set": overrides,
        "--jazzy": FLAG,
        "--interface": dds,
        "--peer": dds,
        "--duration": numbers(floats),
        "--drop-scans": numbers(floats),
        "--drop-beams": numbers(floats),
        "--nan-odometry-after": numbers(floats),
        "--report": paths,
    },
    "hil": {
        "--scenario": scenarios,
        "--set": overrides,
        "--jazzy": FLAG,
        "--interface": dds,
        "--peer": dds,
        "--out": paths,
        "--discovery-timeout": numbers(floats),
        "--transport": st.one_of(st.sampled_from(["cyclonedds", "rclpy", "zenoh"]), texts),
        "--meshcat": FLAG,
        "--meshcat-port": numbers(ints),
        "--force": FLAG,
    },
}
REQUIRED = {"--scenario", "--out", "counterexamples", "scenario", "bag"}  # of the commands that have them


def _value(value, laid: dict[str, str]) -> str:
    if isinstance(value, tuple):
        kind, text = value
        return laid[text] if kind == "laid" else text
    return value


@st.composite
def command_lines(draw):
    """(command, argv): each option present or not (required ones mostly present), some repeated."""
    command = draw(st.sampled_from(sorted(COMMANDS)))
    options, positional = [], []
    for option, values in COMMANDS[command].items():
        present = draw(st.integers(0, 9)) < (8 if option in REQUIRED else 3)
        if not present:
            continue
        if values is FLAG:
            options.append((option, None))
            continue
        repeats = draw(st.integers(1, 2)) if option in ("--set", "--peer", "--scenario", "--family") else 1
        for _ in range(repeats):
            value = draw(values)
            (options if option.startswith("--") else positional).append((option, value))
    options = draw(st.permutations(options))
    joined = draw(st.booleans())  # --option=value, or --option value
    return command, options, positional, joined


def _argv(command, options, positional, joined, laid) -> list[str]:
    argv = [command]
    for option, value in options:
        if value is None:
            argv.append(option)
        elif joined:
            argv.append(f"{option}={_value(value, laid)}")
        else:
            argv += [option, _value(value, laid)]
    if positional:
        argv.append("--")  # a positional value starting with '-' is still a value (not --help)
        argv += [_value(value, laid) for _, value in positional]
    return argv


def _strict(text: str):
    def refuse(constant):
        raise ValueError(f"non-standard JSON constant {constant}")

    return json.loads(text, parse_constant=refuse)


def _names(command: str) -> set[str]:
    """Every option and positional name of ``command``: an error message must name one of them."""
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command").choices[command]
    names = {"environment"}  # ROS_DOMAIN_ID: not an option
    for action in sub._actions:
        names.update(action.option_strings or [action.dest])
    return names - {"-h", "--help"}


def _json_files(root: Path) -> dict[Path, float]:
    return {p: p.stat().st_mtime_ns for p in root.rglob("*.json") if p.is_file()}


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(line=command_lines())
def test_every_argument_list_passes_the_checks_or_exits_2_with_one_line(
    line, tmp_path, capsys, monkeypatch, loopback_names_only
):
    work = tmp_path / "work"
    work.mkdir(exist_ok=True)
    monkeypatch.chdir(work)  # relative generated paths land here
    monkeypatch.delenv("ROS_DOMAIN_ID", raising=False)
    laid = _layout(tmp_path / "laid")
    before = _json_files(tmp_path)
    command, options, positional, joined = line
    argv = _argv(command, options, positional, joined, laid)
    try:
        code = check_arguments(argv)
    except SystemExit as stop:
        code = stop.code
    captured = capsys.readouterr()
    event(f"{command}: exit {code}")
    assert "Traceback" not in captured.err + captured.out, argv
    assert code in (0, 2), (argv, code, captured.err)
    if code == 2:
        err = captured.err
        assert err.endswith("\n") and len(err.splitlines()) == 1, (argv, err)
        assert err.startswith("drake-mpccbf") and ": error: " in err, (argv, err)
        assert "usage:" not in err, (argv, err)
        assert any(name in err for name in _names(command)), (argv, err)
    else:
        assert captured.err == "", (argv, captured.err)
    for path, stamp in _json_files(tmp_path).items():
        if before.get(path) != stamp:  # written by the checks: must be strict JSON
            _strict(path.read_text())


def test_checks_accept_good_argument_lists(tmp_path, monkeypatch):
    from drake_mpccbf.verification import campaign

    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("ROS_DOMAIN_ID", raising=False)
    laid = _layout(tmp_path / "laid")
    assert check_arguments(["simulate", "--scenario", "paper-static", "--out", "run"]) == 0
    assert check_arguments(["verify", "--out", "v", "--samples", "1", "--rollouts", "0", "--rollout-s", "1e-3"]) == 0
    monkeypatch.setattr(campaign, "_dask_identity", lambda address, timeout_s: {"type": "Scheduler"})
    with socket.create_server(("127.0.0.1", 0)) as scheduler:  # a port that accepts, said to be a scheduler
        address = f"tcp://127.0.0.1:{scheduler.getsockname()[1]}"
        assert check_arguments(["compare", "--out", "c", "--family", "static", "--scheduler", address]) == 0
    assert check_arguments(["replay", laid["good.json"], "--index", "1"]) == 0
    assert check_arguments(["replay", laid["lenient.json"]]) == 0  # older files may hold Infinity: read leniently
    assert check_arguments(["show-scenario", laid["scenario.yaml"]]) == 0
    emulator = ["turtlebot3-emulator", "--scenario", "paper-static", "--drop-scans", "1", "--drop-beams", "0"]
    assert check_arguments(emulator + ["--duration", "inf", "--nan-odometry-after", "0", "--report", "r.json"]) == 0
    hil = ["hil", "--scenario", "paper-static", "--out", laid["previous-run"], "--force", "--meshcat-port", "65535"]
    assert check_arguments(hil + ["--interface", "lo", "--discovery-timeout", "0.5"]) == 0
    assert not (Path(laid["previous-run"]) / "summary.json").exists()  # --force: the old outputs are gone
    assert (Path(laid["previous-run"]) / "invariance.json").exists()  # and only the command's own
    assert not (tmp_path / "r.json").exists() and not any(os.scandir(tmp_path / "run"))  # checks write nothing
