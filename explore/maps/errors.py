"""Errors raised by the map loaders."""


class MapError(ValueError):
    """A map that cannot be used: bad input data, or no place where the robot fits.

    The message names the map (or file) and the problem.
    """
