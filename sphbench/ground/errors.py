"""Errors a user can cause; the CLI prints their message on one line and exits with the
error's ``exit_code`` (README, "Exit status")."""

EXIT_OK = 0
EXIT_INTERNAL = 1  # a defect of sphbench: a traceback, please report it
EXIT_USAGE = 2  # a bad command line, option, config file or parameter
EXIT_DATA = 3  # a run file or data that cannot be read, written or analysed as asked
EXIT_INSTRUMENT = 4  # an instrument that cannot be reached, answers wrong or fails mid-run
EXIT_INTERRUPTED = 130  # Ctrl-C outside a run (a run stopped by Ctrl-C ends normally, 0)


class SphbenchError(Exception):
    """A user-facing error with a plain one-line message naming the thing and the fix."""

    exit_code = EXIT_USAGE


class ConfigError(SphbenchError):
    """A bad parameter, option or configuration file."""


class RunFileError(SphbenchError):
    """A run file that cannot be read or written as asked."""

    exit_code = EXIT_DATA


class AnalysisError(SphbenchError):
    """Data that cannot support the analysis asked for."""

    exit_code = EXIT_DATA
