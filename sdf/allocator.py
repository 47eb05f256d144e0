"""glibc's allocator told to keep freed memory for reuse: fewer page faults while meshing.

glibc hands big freed blocks back to the OS (it unmaps blocks past its mmap threshold and trims
the heap top past its trim threshold), so each of the mesher's many large temporaries is
page-faulted afresh. A top pad keeps up to ``TOP_PAD`` freed bytes at the top of each heap for the
next allocation. Measured at 256³ on 2 cores (``python -m sdf bench``): S1 0.217 → 0.188 s, S4
0.85 → 0.81 s; peak RSS unchanged. The command line and the service set it at start-up (so the
benchmark's children, ours and the peer's alike, inherit it); a library user may call
:func:`keep_freed_memory` or set glibc's own ``MALLOC_TOP_PAD_`` variable.
"""

from __future__ import annotations

import ctypes
import os
import sys

TOP_PAD = 64 << 20  # bytes kept at the top of a heap when it shrinks (glibc's default: 128 KiB)
M_TOP_PAD = -2  # mallopt's parameter number (glibc malloc.h)
ENV = "MALLOC_TOP_PAD_"  # glibc reads this at start-up; a value there wins over ours


def keep_freed_memory(pad: int = TOP_PAD) -> bool:
    """Sets glibc's M_TOP_PAD for this process and, through ``MALLOC_TOP_PAD_``, for the
    processes it starts (forked ones inherit it anyway). Returns whether it set it here: not on
    other platforms or C libraries, nor where ``MALLOC_TOP_PAD_`` was already set (glibc has
    then applied that value)."""
    if not sys.platform.startswith("linux") or ENV in os.environ:
        return False
    os.environ[ENV] = str(int(pad))
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):  # a C library without mallopt (musl)
        return False
    mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    return mallopt(M_TOP_PAD, int(pad)) == 1
