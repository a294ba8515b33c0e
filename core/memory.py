"""Keeping the memory a render holds close to the arrays it has alive.

NumPy's arrays come from the C allocator.  glibc's malloc serves blocks
below its mmap threshold from heaps, and raises that threshold up to 32 MiB
each time a larger mapped block is freed; after that, the passes' blocks
and the parts drawn by the threads are carved from heaps, and freed ones
stay resident until the heap is trimmed.  Worse, every thread that
allocates gets a heap (an "arena") of its own: what the camera pass's
parts, a light's preparation (on a worker, :func:`core.threads.beating`)
and the shadow maps' parts free on one thread is not reused by the next
allocation on another.  At 1M triangles and 1920x1080 this kept 100-290
MiB resident above the arrays alive (docs/memory.md).

Two remedies, both of glibc only (elsewhere nothing is done), neither
changing an array:

- on import, the process's arenas are limited to one
  (``mallopt(M_ARENA_MAX, 1)``), unless the environment sets
  ``MALLOC_ARENA_MAX`` itself: the threads then reuse each other's freed
  blocks.  NumPy allocates few, large blocks, so the shared lock costs
  nothing measurable (the render's CPU time and page faults went down).
  A process that has already made more than eight arenas keeps its own
  limit (glibc fixes it then).
- :func:`trim` (``malloc_trim``) returns the free pages of every heap; it
  is called where a pass has dropped its temporaries and the next
  allocates its own.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import sys

M_ARENA_MAX = -8      # glibc's malloc.h


def _glibc():
    """The C library when it is glibc (it has malloc_trim and mallopt), else None."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        libc.malloc_trim.argtypes, libc.malloc_trim.restype = [ctypes.c_size_t], ctypes.c_int
        libc.mallopt.argtypes, libc.mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    except (OSError, AttributeError):   # not glibc (musl has neither)
        return None
    return libc


_LIBC = _glibc()
_TRIM = None if _LIBC is None else _LIBC.malloc_trim
if _LIBC is not None and "MALLOC_ARENA_MAX" not in os.environ:
    _LIBC.mallopt(M_ARENA_MAX, 1)


def trim():
    """Return the free memory of the C allocator's heaps to the operating system (glibc; else nothing).

    Costs a walk of the free blocks (well under a millisecond for a render's
    heaps); no array changes."""
    if _TRIM is not None:
        _TRIM(0)
