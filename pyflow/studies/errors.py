"""The error of the result reports (pyflow.studies.results and the reports it
gathers, such as pyflow.studies.wake): its own module, so that they import it from
here and not from each other."""

__all__ = ["ResultsError"]


class ResultsError(ValueError):
    """The store lacks what a report or check needs (the message says what)."""
