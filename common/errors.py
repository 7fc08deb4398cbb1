"""The user-facing error family.

Every error that a user can cause (bad config, unknown map, malformed map file,
bad message, missing checkpoint, bad action) derives from :class:`ScenaugError`
and carries a one-line message that names the problem. The CLI prints exactly
that line; anything else is a bug and keeps its traceback.
"""


class ScenaugError(ValueError):
    """Base of all user-facing errors; the message is one line naming the problem."""


class ConfigError(ScenaugError):
    """A configuration key or value is wrong."""


class MapError(ScenaugError):
    """An unknown map name, a malformed map file, or an infeasible task."""


class ActionError(ScenaugError):
    """An action with the wrong shape, a NaN, or a value outside [-1, 1]."""


class SchemaError(ScenaugError):
    """A wire message that fails validation (version, type, shape, dtype, NaN, size)."""


class CheckpointError(ScenaugError):
    """A missing, corrupt or incompatible checkpoint."""


class WeightsError(ScenaugError):
    """Policy weights from the wire or a file with a wrong name, shape, dtype or a non-finite value."""


class RunDirError(ScenaugError):
    """The run directory cannot be created or written (read-only, full disk, a file in the way)."""
