"""One BLAS thread for planning processes: the fleet planner's matrices are small (2N ≤ 200 rows),
where OpenBLAS's thread pool only contends — on a loaded 2-core machine a 100 × 100 solve took
9 ms with the default pool and 0.5 ms with one thread (docs/benchmarks.md, "N = 50 and 100: profile").

``OPENBLAS_NUM_THREADS=1`` works only before numpy loads OpenBLAS; ``single_blas_thread`` sets it
for the libraries already loaded (numpy's and scipy's, found in ``/proc/self/maps``) through their
``*set_num_threads*`` entry points, as threadpoolctl does.  It changes the whole process: call it
from a command's entry point, not from library code.
"""
from __future__ import annotations

import ctypes
import os

#: Entry points that set an OpenBLAS pool's size, by build (scipy-openblas 64-bit and 32-bit int, plain).
SETTERS = ("scipy_openblas_set_num_threads64_", "scipy_openblas_set_num_threads", "openblas_set_num_threads64_",
           "openblas_set_num_threads")


def loaded_openblas(maps: str = "/proc/self/maps") -> list[str]:
    """Paths of the OpenBLAS libraries mapped into this process ([] where /proc is absent)."""
    try:
        with open(maps, encoding="utf-8") as f:
            lines = f.read().splitlines()
    except OSError:
        return []
    paths = {line.split()[-1] for line in lines if "openblas" in line.rsplit("/", 1)[-1].lower() and "/" in line}
    return sorted(p for p in paths if os.path.isfile(p))


def single_blas_thread(threads: int = 1) -> int:
    """Set every loaded OpenBLAS to ``threads`` threads; how many libraries were set."""
    import numpy  # noqa: F401  (loads numpy's OpenBLAS first)

    done = 0
    for path in loaded_openblas():
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for name in SETTERS:
            setter = getattr(lib, name, None)
            if setter is not None:
                setter.argtypes, setter.restype = [ctypes.c_long], None  # int or 64-bit int: a long is both
                setter(threads)
                done += 1
                break
    return done
