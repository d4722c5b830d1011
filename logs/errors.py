"""Errors of the flight log, on the matching builtins (STYLE.md, "Errors")."""


class LogError(Exception):
    """Base of every error raised by :mod:`logs`."""


class LogInputError(LogError, ValueError):
    """A value handed to the log has the wrong shape, type or range; nothing was queued."""


class LogClosedError(LogError, RuntimeError):
    """The flight log was used after :meth:`logs.writer.FlightLog.close`."""


class LogWriteError(LogError, OSError):
    """The writer thread failed to write the file; raised by ``close`` with the cause."""


class LogReadError(LogError, ValueError):
    """A file is not a readable flight log (not MCAP, or no complete chunk to recover)."""


class ViewerError(LogError, RuntimeError):
    """No Rerun viewer could be started (none installed, or nowhere to show it)."""
