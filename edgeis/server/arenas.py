"""Bounded allocator arenas for the server process (glibc): zenoh's threads copy payloads out.

glibc's malloc gives each thread that allocates its own arena, up to 8 per core, and an arena
keeps the memory it once held. Every zenoh thread that runs a queryable callback copies the
query's payload into a Python ``bytes`` (up to ``max_request_bytes``) and frees it once the query
is refused or answered; under a flood of large queries that leaves tens of MiB resident per arena
(measured: 83 MiB of growth for 10,000 queries of 58 KB, 30 MiB with two arenas). Capping the
arenas at the start of the process, as ``MALLOC_ARENA_MAX`` would, keeps the server's memory
within its configured bounds plus a small constant.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import logging

log = logging.getLogger(__name__)

M_ARENA_MAX = -8  # glibc's mallopt parameter number (malloc.h)
SERVER_ARENAS = 2


def limit_malloc_arenas(count: int = SERVER_ARENAS) -> bool:
    """Cap glibc's malloc arenas at ``count`` for this process; False where libc is not glibc
    (or refuses), in which case nothing changes."""
    if count < 1:
        raise ValueError(f"count must be >= 1, got {count}")
    name = ctypes.util.find_library("c")
    if name is None:
        return False
    try:
        libc = ctypes.CDLL(name)
        mallopt = libc.mallopt
    except (OSError, AttributeError):  # not glibc: no mallopt, nothing to cap
        log.debug("no mallopt in %s; malloc arenas left as they are", name)
        return False
    mallopt.argtypes = (ctypes.c_int, ctypes.c_int)
    mallopt.restype = ctypes.c_int
    return bool(mallopt(M_ARENA_MAX, count))
