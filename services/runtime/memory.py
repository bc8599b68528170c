"""The peak resident memory of this process, as summary.json and the soak benchmark report it,
and handing back what a finished run no longer holds."""

from __future__ import annotations

import ctypes
import ctypes.util
import gc
import resource
import sys


def peak_rss_mb() -> float:
    """The most resident memory this process has held so far, in MiB (getrusage's ru_maxrss:
    KiB on Linux, bytes on macOS)."""
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak / (1024.0 * 1024.0) if sys.platform == "darwin" else peak / 1024.0


def release_memory() -> None:
    """Collect garbage and hand the heap's free pages back to the system (glibc's
    malloc_trim), so that what a finished run's stepping held is not added to what the
    summary then uses: a peak RSS is a high-water mark."""
    gc.collect()
    if not sys.platform.startswith("linux"):
        return
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        libc.malloc_trim(0)
    except (OSError, AttributeError):  # not glibc (musl has no malloc_trim): nothing to do
        pass
