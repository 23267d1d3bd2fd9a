"""Sample-level progress of scene rendering, also across worker processes: a shared counter the renderers bump.

The scene renderers call :func:`tick` after every sensor sample they write; :func:`simradar.synth.dataset.synthesize`
installs a ``multiprocessing.Value`` (inherited by its forked workers) and reports its value. Without an installed
counter a tick does nothing, so the renderers work the same when called on their own.
"""

from __future__ import annotations

__all__ = ["install", "tick"]

_COUNTER = None


def install(counter) -> None:
    """Count the ticks of this process (and of the processes it forks afterwards) in ``counter`` (None: stop)."""
    global _COUNTER
    _COUNTER = counter


def tick(n: int = 1) -> None:
    counter = _COUNTER
    if counter is not None:
        with counter.get_lock():
            counter.value += n
