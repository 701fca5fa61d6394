"""core/blas_threads: finds the OpenBLAS libraries a process maps and sets their pools to one thread."""
from __future__ import annotations

import numpy as np

from microdubins_ros.core.blas_threads import loaded_openblas, single_blas_thread


def test_only_mapped_openblas_files_are_listed(tmp_path):
    lib = tmp_path / "libscipy_openblas64_-abc.so"
    lib.write_bytes(b"")
    maps = tmp_path / "maps"
    maps.write_text(f"7f00-7f01 r-xp 00000000 08:01 1 {lib}\n7f01-7f02 r-xp 00000000 08:01 2 /usr/lib/libm.so.6\n"
                    "7f02-7f03 rw-p 00000000 00:00 0 [heap]\n")
    assert loaded_openblas(str(maps)) == [str(lib)]
    assert loaded_openblas(str(tmp_path / "absent")) == []


def test_one_thread_leaves_numpy_working():
    assert single_blas_thread() >= 0
    a = np.random.default_rng(0).normal(size=(50, 50)) + 50 * np.eye(50)
    x = np.linalg.solve(a, np.ones(50))
    assert np.allclose(a @ x, 1.0)
