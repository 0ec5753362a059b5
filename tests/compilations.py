"""Counting XLA compilations (JAX's ``backend_compile`` events), for the tests that programs are
compiled once per model and shape."""

import collections
import contextlib

import jax

_events = collections.Counter()
jax.monitoring.register_event_duration_secs_listener(
    lambda event, duration, **_: _events.update(
        {"compiled": 1} if event.endswith("backend_compile_duration") else {}))


@contextlib.contextmanager
def compilations():
    """Within it, ``count()`` is the number of XLA compilations since it was entered."""
    before = _events["compiled"]
    yield lambda: _events["compiled"] - before
