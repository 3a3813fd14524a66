"""evgrid's exception types: every user mistake is one of these, with a one-line message."""

from __future__ import annotations


class EvgridError(Exception):
    """Base class of the errors evgrid raises for bad input."""


class MassError(EvgridError, ValueError):
    """A mass array is malformed: wrong last axis, negative masses, or sums other than 1."""


class ParameterError(EvgridError, ValueError):
    """A parameter is outside its allowed range (for example alpha_pred outside (0, 0.5))."""


class GeometryError(EvgridError, ValueError):
    """Grids that must share a geometry do not (shape, resolution, origin or frame)."""


class InputFormatError(EvgridError, ValueError):
    """A file or message cannot be read: truncated or malformed bag, missing topic, NaN where
    a number is required, unknown frame."""


class PoseUnavailableError(InputFormatError):
    """A stamp has no pose (yet): the odometry or a tf link has not started, or the stamp lies
    in a gap beyond the tolerance. A front end skips such a scan and counts it, as ROS's tf
    message filter does, instead of stopping."""


class OutputError(EvgridError):
    """An output folder cannot be used: it holds files evgrid did not write, it is a file, or it
    cannot be written (permissions, a read-only or full disk)."""
