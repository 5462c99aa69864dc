"""Exceptions of the shared fleet layer."""


class FleetError(Exception):
    """Base class of this package's errors."""


class FleetFileError(FleetError):
    """A fleet file that cannot be used; the message names the file and the offending field."""
