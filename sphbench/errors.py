"""Errors a user can cause; the CLI prints their message on one line and exits non-zero."""


class SphbenchError(Exception):
    """A user-facing error with a plain one-line message naming the thing and the fix."""


class ConfigError(SphbenchError):
    """A bad parameter, option or configuration file."""


class RunFileError(SphbenchError):
    """A run file that cannot be read or written as asked."""


class AnalysisError(SphbenchError):
    """Data that cannot support the analysis asked for."""
