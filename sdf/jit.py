"""Compiled kernels: numba, beside the numpy code that stays their reference.

A kernel is a function in the subset of Python that numba compiles. ``kernel`` compiles it
``nogil`` (so the sparse mesher's threads run kernels side by side) and ``cache=True`` (so a
process loads the machine code from disk instead of compiling it: seconds per kernel the first
time, milliseconds after). Every kernel has a numpy reference, which defines the result; the tests
check that the two agree to the last bit. Kernels run where ``ENABLED``: numba is installed and
``SDF_JIT`` is not ``0``/``false``/``off`` (``SDF_JIT=0`` runs the numpy references everywhere).

Where the cache goes: numba writes it to ``__pycache__`` beside the source when that folder is
writable, else under ``NUMBA_CACHE_DIR``. When neither would work (an image whose root is
read-only), this module points ``NUMBA_CACHE_DIR`` at a folder of the temp directory and, if
``SDF_JIT_SEED`` names a cache compiled at build time (the Dockerfile's ``python -m sdf warm``),
copies that seed there first, so a container's first request loads its kernels instead of
compiling them. This must happen before numba is imported, hence here, at import.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

OFF = {"0", "false", "no", "off"}


def _wanted() -> bool:
    return os.environ.get("SDF_JIT", "1").strip().lower() not in OFF


def _cache_dir() -> Path | None:
    """Where numba will keep its cache (None: beside the sources, which are writable)."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return Path(os.environ["NUMBA_CACHE_DIR"])
    if os.access(Path(__file__).parent, os.W_OK):
        return None
    target = Path(tempfile.gettempdir()) / f"sdf-numba-{os.getuid()}"
    os.environ["NUMBA_CACHE_DIR"] = str(target)
    return target


def _seed(target: Path | None) -> None:
    """Copy the build-time cache (``SDF_JIT_SEED``) into an empty cache folder."""
    seed = os.environ.get("SDF_JIT_SEED")
    if not seed or target is None or not Path(seed).is_dir() or Path(seed) == target:
        return
    if target.is_dir() and any(target.iterdir()):
        return
    try:
        shutil.copytree(seed, target, dirs_exist_ok=True)
    except OSError:
        pass  # an unwritable temp dir: numba then compiles in memory (correct, only slower)


numba = None
if _wanted():
    _seed(_cache_dir())
    try:
        import numba
    except ImportError:  # numba is a dependency; without it the numpy references run
        numba = None

ENABLED = numba is not None
KERNELS: list = []  # every compiled kernel, for ``cache_stats``


def kernel(fn=None, **options):
    """``fn`` compiled by numba (nopython, nogil, cached) where ENABLED, else ``fn`` unchanged.

    Callers choose the numpy path when ``not ENABLED``: uncompiled, a kernel's loops are plain
    Python and far too slow for real grids (they still give the same results)."""
    if fn is None:
        return lambda f: kernel(f, **options)
    if not ENABLED:
        return fn
    try:
        compiled = numba.njit(cache=True, nogil=True, **options)(fn)
    except RuntimeError:  # no cache locator for this source (a zip, an interactive session)
        compiled = numba.njit(cache=False, nogil=True, **options)(fn)
    KERNELS.append(compiled)
    return compiled


def cache_stats() -> dict:
    """How this process got its kernels' machine code so far: loaded from the disk cache
    (``hits``) or compiled (``misses``), summed over kernels and argument types."""
    hits = sum(sum(k.stats.cache_hits.values()) for k in KERNELS)
    misses = sum(sum(k.stats.cache_misses.values()) for k in KERNELS)
    return {"kernels": len(KERNELS), "hits": hits, "misses": misses}
