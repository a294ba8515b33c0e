"""Per-stage timings of a render, filled by the renderer and the shadow techniques.

``Renderer.timings`` is a :class:`StageTimes`; benchmarks read it instead of
timing private functions.  A stage's name says its pass and its step, e.g.
``"shadow_map: render"``; the times of a stage run several times (once per
light, say) add up.
"""

from __future__ import annotations

import time
from contextlib import contextmanager


class StageTimes:
    """Seconds per stage, in the order the stages first ran.

    ``seconds`` : dict name -> float, the total wall time of each stage.
    ``cpu_seconds`` : dict name -> float, the process's CPU time in each stage
        (every thread's, ``time.process_time``: how many cores the stage kept busy).
    """

    def __init__(self):
        self.seconds = {}
        self.cpu_seconds = {}

    @contextmanager
    def stage(self, name):
        """Time the ``with`` block as (part of) stage ``name``."""
        start, cpu = time.perf_counter(), time.process_time()
        try:
            yield
        finally:
            self.seconds[name] = self.seconds.get(name, 0.0) + (time.perf_counter() - start)
            self.cpu_seconds[name] = self.cpu_seconds.get(name, 0.0) + (time.process_time() - cpu)

    def clear(self):
        self.seconds.clear()
        self.cpu_seconds.clear()

    def __repr__(self):
        return "StageTimes(" + ", ".join(f"{k}={v * 1000:.1f} ms" for k, v in self.seconds.items()) + ")"
