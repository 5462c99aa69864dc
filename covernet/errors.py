"""Exceptions raised by the coverage method."""


class CovernetError(Exception):
    """Base class of every error this package raises on bad input."""


class GeometryError(CovernetError):
    """The leading polytope, the core or a simplex violates the method's assumptions.

    Attributes:
        part: the input at fault: ``"boundary"``, ``"core"`` or ``"layers"``.
    """

    def __init__(self, message: str, part: str = "boundary") -> None:
        super().__init__(message)
        self.part = part


class TargetError(CovernetError):
    """A target set is malformed: a bad CSV row, a non-positive intensity, no targets."""


class GainError(CovernetError):
    """Gains or poles that do not make the closed loop Hurwitz."""
