"""Exceptions of subsoil, in one place.

Each subclasses a builtin so callers may catch either the specific class or the builtin
(the python-control convention). The command line turns any of them into a one-line message and
exit status 2.
"""

__all__ = ["SubsoilError", "ConfigError", "DataError", "SpecError", "ModelError", "HardwareError"]


class SubsoilError(Exception):
    """Base class of every error subsoil raises on purpose."""


class ConfigError(SubsoilError, ValueError):
    """A preset or configuration file is missing, misspelt, of the wrong type or out of range."""


class DataError(SubsoilError, ValueError):
    """Input data (a measurement file, a log, a model JSON) is unreadable or inconsistent."""


class SpecError(SubsoilError, ValueError):
    """Design specifications that cannot be met, or are impossible in themselves."""


class ModelError(SubsoilError, ValueError):
    """A model that cannot be built or used as asked (unstable, wrong shape, wrong units)."""


class HardwareError(SubsoilError, RuntimeError):
    """A hardware backend failed: bus down, device missing, timing lost."""
