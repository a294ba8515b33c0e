"""Keeping the memory a render holds close to the arrays it has alive.

NumPy's arrays come from the C allocator.  glibc's malloc gives every
thread that allocates a heap (an "arena") of its own, serves blocks below
its mmap threshold from it (a threshold it raises up to 32 MiB each time a
larger mapped block is freed), and reuses a freed block only for the
allocations of the threads of that arena.  What the camera pass's parts, a
light's preparation (on a worker, :func:`core.threads.beating`) and the
shadow maps' parts free on one thread then stays resident while the next
allocation on another thread takes new pages: at 1M triangles and
1920x1080 this kept 100-290 MiB resident above the arrays alive
(docs/memory.md).

:func:`limit_arenas` (called when :mod:`core.render` is imported, before
any of the passes' threads) limits the process to one arena with glibc's
``mallopt(M_ARENA_MAX, 1)``, unless the environment sets
``MALLOC_ARENA_MAX`` itself: the threads then reuse each other's freed
blocks.  NumPy allocates few, large blocks, so the shared lock costs
nothing measurable (the renders' CPU time was unchanged and their page
faults fewer).  A process that has already made more than eight arenas
(a host application with many threads) keeps glibc's own limit, which is
fixed by then; other C libraries and systems are left alone.  No array
changes.  (Trimming the heaps between passes, ``malloc_trim``, lowered the
peak no further once the arenas were one, and cost page faults; a fixed
mmap threshold cost 50-80% more CPU time.)
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import sys

M_ARENA_MAX = -8      # glibc's malloc.h


def _glibc():
    """The C library when it is glibc (it has mallopt and gnu_get_libc_version), else None."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        if not hasattr(libc, "gnu_get_libc_version"):   # glibc's own: musl's mallopt does nothing
            return None
        libc.mallopt.argtypes, libc.mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    except (OSError, AttributeError):
        return None
    return libc


_LIBC = _glibc()
_LIMITED = []


def limit_arenas():
    """Limit the C allocator to one arena (glibc, unless MALLOC_ARENA_MAX is set); once per process.

    Returns True when the limit was set now or before, False when it was left to the environment
    or the C library is not glibc."""
    if not _LIMITED:
        _LIMITED.append(_LIBC is not None and "MALLOC_ARENA_MAX" not in os.environ
                        and _LIBC.mallopt(M_ARENA_MAX, 1) == 1)
    return _LIMITED[0]
