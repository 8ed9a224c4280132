"""The error of the figures."""


class PlotError(ValueError):
    """The store lacks what the figure needs, or an option is out of range (the
    message says what).  Programming errors are never turned into a PlotError."""
