"""The C allocator's settings for training processes: freed memory is kept for the next step.

torch allocates every activation and gradient afresh on the CPU (it has no caching allocator
there). glibc's malloc serves blocks from 128 KiB up (a threshold it raises by itself to the size
of the largest block freed so far) with fresh pages from the kernel, and gives the top of its heap
back once more than twice that threshold lies free at it. A training step frees its tensors at its
end, so the next step asks the kernel for the same pages again, and the kernel zeroes each one on
its first touch: a ReLU into a fresh 2 MiB output cost 1.7 ms under load, in place 0.1 ms.

`keep_freed_memory` keeps blocks of up to 32 MiB (glibc's largest threshold) on the heap and lets
the heap keep what is freed, so a step reuses the memory of the step before. The arithmetic is
unchanged (torch aligns every block to 64 bytes whichever way it comes), so runs compute the same
numbers bit for bit (`tests/trainer/test_memory.py`); what changes is the time. `python -m
bench.bench_memory --rounds 3` on a 2-core AMD EPYC, one torch thread, load average 3.8-4.3 (two
SAC trainings and a reproduction's run beside it), medians of 3 rounds per CPU second, glibc's
settings against freed memory kept: a PAWS policy step 26.0 against 22.9 ms (1.14), an
advantage-model step 84.9 against 80.8 ms (1.05), a SAC update 11.9 against 11.1 ms (1.07), the
parameters equal bit for bit. The process keeps its peak heap.

Elsewhere than glibc it does nothing. `PAWS_MALLOC=default` leaves glibc's own settings.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os

# mallopt(3) parameters (malloc.h)
M_TRIM_THRESHOLD = -1
M_MMAP_THRESHOLD = -3

MMAP_THRESHOLD = 32 * 1024 * 1024  # glibc's largest (HEAP_MAX_SIZE / 2 on 64-bit)
TRIM_THRESHOLD = 1024 * 1024 * 1024
ENV = "PAWS_MALLOC"

_done: bool | None = None


def keep_freed_memory() -> bool:
    """Set the process's malloc to keep freed memory (once a process); whether it took effect."""
    global _done
    if _done is None:
        _done = os.environ.get(ENV, "keep") != "default" and _mallopt()
    return _done


def _mallopt() -> bool:
    name = ctypes.util.find_library("c")
    if name is None:
        return False
    try:
        libc = ctypes.CDLL(name)
        mallopt = libc.mallopt
    except (OSError, AttributeError):  # not glibc
        return False
    mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    return bool(mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD)) and bool(mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD))
