"""What a comparison campaign found, as typed values: a run's spec, its row of comparison.csv, a line of
comparison.md.

``campaign.run_spec`` gives a ``CampaignRow``, ``campaign.aggregate`` a ``CampaignGroup`` per family,
perception and controller; ``to_json`` gives each one's columns in the file's order.
"""

from __future__ import annotations

import dataclasses as dc


@dc.dataclass(frozen=True)
class RunSpec:
    """One run of a campaign."""

    family: str
    index: int
    perception: str  # "lidar" or "oracle"
    controller: str  # a key of campaign.CONTROLLERS
    seed: int = 0
    overrides: tuple[str, ...] = ()  # KEY=VALUE on paper-static, the base of every scenario (the plant, say)


@dc.dataclass(frozen=True, kw_only=True)
class CampaignRow:
    """One run of a campaign, judged by ground truth (module docstring of ``campaign``)."""

    spec: RunSpec  # its columns first: family, index, perception, controller, seed, overrides
    plant: str
    robot_profile: str  # the robot the scenario drives (config/robots.yaml)
    mismatch_study: bool  # the controller was let model another robot than the plant
    obstacles: int
    max_obstacle_speed: float  # [m/s]
    start_in_kernel: bool  # the start lies inside the kernel of every obstacle
    moving_obstacles: int
    reached: bool  # by ground truth
    success: bool  # arrived (by the odometry, when it drifts), and h >= -DCBF_TOLERANCE throughout
    violation: bool  # a keep-out circle was entered
    collision: bool  # the footprint touched an obstacle
    timeout: bool  # not arrived
    deadlock: bool  # not arrived, and moved less than DEADLOCK_MOVE_M in the last DEADLOCK_WINDOW_S
    min_h: float | None  # [m^2]
    min_clearance_m: float | None
    time_to_goal_s: float | None
    final_distance_m: float  # from the goal position at the run's end, by ground truth: how near a timeout came
    path_length_m: float
    control_effort: float  # integral of the normalised ||u||^2 [s]
    fallback_steps: int
    beyond_tables_steps: int  # steps with an obstacle beyond the kernel tables' top speed
    time_capped_steps: int  # steps whose IPOPT solve stopped at its CPU cap: the row may differ on another machine
    escape_found: bool | None  # after an entry among several obstacles, a joint escape existed; None otherwise
    way_through: bool | None  # a failed run's scenario had a way to the goal in time (verification/way_through.py);
    # None: the run succeeded, and was not searched
    steps: int
    solve_time_median_ms: float  # wall clock
    solve_time_p95_ms: float

    def to_json(self) -> dict:
        """The row of comparison.csv: the spec's columns, then the rest in order."""
        rest = {field.name: getattr(self, field.name) for field in dc.fields(self) if field.name != "spec"}
        return {**dc.asdict(self.spec), **rest}

    @classmethod
    def from_json(cls, data: dict) -> CampaignRow:
        """The row of a ``to_json`` mapping (a line of a campaign's journal, ``campaign.JOURNAL``)."""
        spec = {field.name: data[field.name] for field in dc.fields(RunSpec)}
        spec["overrides"] = tuple(spec["overrides"])
        names = [field.name for field in dc.fields(cls) if field.name != "spec"]
        return cls(spec=RunSpec(**spec), **{name: data[name] for name in names})


@dc.dataclass(frozen=True, kw_only=True)
class CampaignGroup:
    """The runs of one family, perception mode and controller: a line of comparison.md."""

    family: str
    perception: str
    controller: str
    runs: int
    success_rate: float
    collision_rate: float
    violation_rate: float
    timeout_rate: float
    deadlock_rate: float
    min_clearance_m: float
    median_clearance_m: float  # medians: NaN where no run has the value
    median_time_to_goal_s: float
    median_path_length_m: float
    median_control_effort: float
    fallback_steps: int
    started_in_kernel: int
    one_mover_runs_in_kernel: int  # one obstacle, moving, the start inside its kernel: these must never enter
    one_mover_entries_in_kernel: int
    multi_obstacle_entries: int  # entries among several obstacles
    entries_with_an_escape: int  # of those, the ones after which the escape search found a joint escape
    no_way_through: int  # failed runs whose scenario had no way to the goal in time, as far as the search found
    controller_failures: int  # failed runs whose scenario had a way through
    passable_success_rate: float  # success among the runs that had a way through (succeeded, or a way was found)
    passable_deadlocks: int  # deadlocks among those
    median_step_ms: float  # per-step controller solve, wall clock

    def to_json(self) -> dict:
        return dc.asdict(self)
