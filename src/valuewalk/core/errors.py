"""The one exception type for bad user input.

Every validation in valuewalk raises :class:`InputError` with a short message that names the
problem; the CLI prints that message on one line and exits with status 2.
"""

__all__ = ["InputError", "ValueWalkWarning"]


class InputError(ValueError):
    """Malformed or inconsistent input (files, shapes, probabilities, options).

    ``field``: the configuration field (or fields) the message is about, where there is one.
    Library messages name fields (``num_successors must be at least 1``); the command line shows
    each field's flag in its place (``--num-successors must be at least 1``).
    """

    def __init__(self, message: str, field: str | tuple[str, ...] | None = None):
        super().__init__(message)
        self.field = field


class ValueWalkWarning(UserWarning):
    """Something a user should know about a run (the CLI prints it as one line)."""
