"""The error of a scenario that cannot be run: every check of one raises it."""


class ScenarioError(ValueError):
    """A scenario that cannot be run; the message names the offending key."""


def require(condition: bool, key: str, message: str) -> None:
    """Raise ``ScenarioError("'key' message")`` unless ``condition``: each section's ``check`` and the scenario's
    cross-cutting rules (config/validation.py) name the key they refuse this way."""
    if not condition:
        raise ScenarioError(f"'{key}' {message}")
