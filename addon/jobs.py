"""Running core from Blender: progress, cancellation and error messages.

core reports progress through ``progress(fraction, message)`` callables and
stops when such a callable raises :class:`core.Cancelled`; this module adapts
that protocol to the RenderEngine (``update_progress`` / ``test_break``) and
to a plain cancel flag (the Compare operator's background thread), and turns
exceptions into one-line messages for ``self.report``.
"""

import threading
import traceback

from .. import core


class EngineProgress:
    """A core progress callback driving a RenderEngine's progress bar.

    Parameters
    ----------
    engine : bpy.types.RenderEngine
    start, stop : float
        The part of the engine's progress bar that this stage covers.
    """

    def __init__(self, engine, start=0.0, stop=1.0):
        self.engine, self.start, self.stop = engine, start, stop

    def __call__(self, fraction, message=""):
        # test_break is Esc in the render window (or the job being killed).
        if self.engine.test_break():
            raise core.Cancelled("render cancelled")
        fraction = min(max(float(fraction), 0.0), 1.0)
        self.engine.update_progress(self.start + (self.stop - self.start) * fraction)
        if message:
            self.engine.update_stats("Chiaro", str(message))

    def stage(self, start, stop):
        """The same bar, restricted to [start, stop] of this stage."""
        span = self.stop - self.start
        return EngineProgress(self.engine, self.start + span * start, self.start + span * stop)


class FlagProgress:
    """A core progress callback for background threads: records the latest
    fraction and message, and raises :class:`core.Cancelled` once
    :meth:`cancel` was called (from any thread)."""

    def __init__(self):
        self._cancel = threading.Event()
        self.fraction = 0.0
        self.message = ""

    def cancel(self):
        self._cancel.set()

    @property
    def cancelled(self):
        return self._cancel.is_set()

    def __call__(self, fraction, message=""):
        if self._cancel.is_set():
            raise core.Cancelled("cancelled")
        self.fraction = min(max(float(fraction), 0.0), 1.0)
        if message:
            self.message = str(message)


# Exceptions whose message is written for the user (they name the field, the
# value and the fix, STYLE.md): shown as they are.
_USER_ERRORS = (core.SceneError, ValueError, OSError, RuntimeError)


def describe(exc):
    """A one-line message for ``self.report`` (no traceback in the UI).

    Unexpected exceptions are also printed with their traceback to the
    console, where a bug report can pick them up.
    """
    if isinstance(exc, _USER_ERRORS) and str(exc):
        return f"Chiaro: {exc}"
    traceback.print_exception(type(exc), exc, exc.__traceback__)
    return f"Chiaro: unexpected {type(exc).__name__}: {exc} (the system console has the details)"
