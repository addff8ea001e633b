"""Limiting the BLAS thread count around a stress solve."""

from __future__ import annotations

import ctypes
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any


_CONTROLS: list[tuple[Any, Any]] | None = None


def _openblas_controls() -> list[tuple[Any, Any]]:
    """The ``(get_num_threads, set_num_threads)`` functions of every OpenBLAS loaded in the process.

    Found once, from ``/proc/self/maps``: reading and parsing the map costs milliseconds, more than
    a whole small design, and numpy's and scipy's copies are loaded at import. An empty result (no
    OpenBLAS found yet) is not cached, so a library loaded later is still found.
    """
    global _CONTROLS
    if _CONTROLS is not None:
        return _CONTROLS
    try:
        paths = {ln.split()[-1] for ln in Path("/proc/self/maps").read_text().splitlines()
                 if "openblas" in ln.lower() and ln.split()[-1].startswith("/")}
    except OSError:
        paths = set()
    controls = []
    for p in sorted(paths):
        try:
            lib = ctypes.CDLL(p)
        except OSError:
            continue
        for suffix in ("", "64_"):
            get = getattr(lib, f"scipy_openblas_get_num_threads{suffix}", None) or \
                getattr(lib, f"openblas_get_num_threads{suffix}", None)
            put = getattr(lib, f"scipy_openblas_set_num_threads{suffix}", None) or \
                getattr(lib, f"openblas_set_num_threads{suffix}", None)
            if get is not None and put is not None:
                controls.append((get, put))
                break
    if controls:
        _CONTROLS = controls
    return controls


@contextmanager
def blas_threads(k: int | None) -> Iterator[None]:
    """Limit OpenBLAS (numpy's and scipy's copies) to ``k`` threads inside the block; ``None``: no change.

    The design's dense kernels are small (n below a few hundred), so threading them costs more in
    synchronisation than it gains, and far more when other processes share the cores: one thread is
    the faster choice there. Best effort: silently does nothing where OpenBLAS is not found.
    """
    if k is None:
        yield
        return
    setters = []
    for get, put in _openblas_controls():
        setters.append((put, int(get())))
        put(int(k))
    try:
        yield
    finally:
        for put, old in setters:
            put(old)
