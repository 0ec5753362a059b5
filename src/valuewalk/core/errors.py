"""The one exception type for bad user input.

Every validation in valuewalk raises :class:`InputError` with a short message that names the
problem; the CLI prints that message on one line and exits with status 2.
"""

__all__ = ["InputError", "ValueWalkWarning"]


class InputError(ValueError):
    """Malformed or inconsistent input (files, shapes, probabilities, options)."""


class ValueWalkWarning(UserWarning):
    """Something a user should know about a run (the CLI prints it as one line)."""
