"""The error of a scenario that cannot be run: every check of one raises it."""


class ScenarioError(ValueError):
    """A scenario that cannot be run; the message names the offending key."""
