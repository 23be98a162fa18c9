"""The plant's clock: its 10 ms tick, durations in whole ticks, and the periods and time bounds set on it [s]."""

PLANT_TICK_S = 0.01  # the turtlebot3 plant's integration step [s] (the emulator's too)
FIRMWARE_PERIOD_TICKS = 2  # the OpenCR's motor loop, INTERVAL_MS_TO_CONTROL_MOTOR = 20 ms, in PLANT_TICK_S


def whole_ticks(duration_s: float) -> int | None:
    """How many PLANT_TICK_S ticks ``duration_s`` [s] is, or None where it is not a whole number of them."""
    ticks = duration_s / PLANT_TICK_S
    return round(ticks) if abs(ticks - round(ticks)) < 1e-9 else None


def tick_offsets(period: float) -> list[float]:
    """The plant's ticks within one ``period`` (a multiple of PLANT_TICK_S) as event offsets [s]: systems that
    tick declare one event per offset, all with this period, so their ticks fall at the same times (Drake's
    k-th time is offset + k period) and at the samples' own."""
    return [j * PLANT_TICK_S for j in range(round(period / PLANT_TICK_S))]


ODOM_PERIOD_S = 0.05  # /odom's period [s]: the emulator's 20 Hz, and the estimator's pose samples under a sweep
# The plant's times are bounded before work: the simulated plant holds a command queue and a tick history as long
# as they are, so an unbounded one (1e6 s) exhausts memory rather than being refused.
PLANT_TIME_BOUNDS_S = {"command_latency_s": 1.0, "wheel_lag_s": 2.0, "scan_latency_s": 1.0}
