"""agridem: a discrete element virtual laboratory for agricultural granular materials."""
import hashlib
import os
import sys
from pathlib import Path

from agridem._version import __version__

__all__ = ["__version__"]


def _use_source_keyed_numba_cache() -> None:
    """Keep numba's compiled kernels in a directory named after the package sources.

    numba checks a cached function only against its own file: a kernel that inlines
    or calls code from another module keeps running the old compiled code after that
    module changes, and gives other results until the stale caches are deleted
    (docs/performance.md). Keying the cache directory on every source file of
    the package makes any edit or upgrade compile afresh. A user's NUMBA_CACHE_DIR is
    kept as the parent directory. Must run before numba compiles anything here.
    """
    import numba

    root = Path(__file__).resolve().parent
    digest = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        digest.update(str(path.relative_to(root)).encode())
        digest.update(path.read_bytes())
    parent = os.environ.get("NUMBA_CACHE_DIR") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.join(Path.home(), ".cache"), "agridem",
        "numba")
    path = os.path.join(parent, digest.hexdigest()[:16])
    try:
        os.makedirs(path, exist_ok=True)
        probe = os.path.join(path, f".write-test-{os.getpid()}")
        with open(probe, "w"):
            pass
        os.remove(probe)
    except OSError:
        return  # not writable: numba's own default (next to the sources) stays
    numba.config.CACHE_DIR = path


def _prefer_openmp_threads() -> None:
    """Try numba's OpenMP threading layer before TBB (then the workqueue).

    A cycle launches two short parallel loops; OpenMP's team starts them with less
    overhead than TBB (docs/performance.md). A user's NUMBA_THREADING_LAYER or
    NUMBA_THREADING_LAYER_PRIORITY wins. Results do not depend on the layer: the
    work is cut into fixed chunks whatever runs them.
    """
    if "NUMBA_THREADING_LAYER" in os.environ or "NUMBA_THREADING_LAYER_PRIORITY" in os.environ:
        return
    import numba

    numba.config.THREADING_LAYER_PRIORITY = ["omp", "tbb", "workqueue"]


# Blocks from this size up get their own mappings, which free() returns to the system.
MMAP_THRESHOLD = 1 << 20


def _return_freed_blocks() -> None:
    """Keep glibc's malloc from holding freed memory that the process no longer uses.

    glibc serves a block above its mmap threshold with a mapping of its own, given
    back to the system when the block is freed, but it raises the threshold (up to
    32 MiB) to the size of every such block freed. After a few neighbour builds their
    temporary arrays, a few MiB each, then come from the heap, which they fragment,
    and the resident set grows by the fragments (docs/performance.md). Setting the
    threshold fixes it at
    ``MMAP_THRESHOLD`` (``mallopt(M_MMAP_THRESHOLD)``; smaller blocks keep coming
    from the heap). The environment variable ``AGRIDEM_MMAP_THRESHOLD`` (bytes) sets
    another value, ``0`` leaves malloc alone, and so does a threshold the user gave
    glibc (``MALLOC_MMAP_THRESHOLD_``, ``GLIBC_TUNABLES``). Results do not depend on it.
    """
    if not sys.platform.startswith("linux") or "MALLOC_MMAP_THRESHOLD_" in os.environ:
        return
    if "mmap_threshold" in os.environ.get("GLIBC_TUNABLES", ""):
        return
    try:
        value = int(os.environ.get("AGRIDEM_MMAP_THRESHOLD", MMAP_THRESHOLD))
    except ValueError:
        return
    if value <= 0:
        return
    import ctypes

    try:
        mallopt = ctypes.CDLL(None).mallopt  # glibc; other C libraries may lack it
    except (OSError, AttributeError):
        return
    mallopt.argtypes = (ctypes.c_int, ctypes.c_int)
    m_mmap_threshold = -3
    mallopt(m_mmap_threshold, min(value, 1 << 30))


def _skip_numba_blas_probe() -> None:
    """Spare every agridem process numba's import of ``scipy.linalg`` (16 MiB resident).

    When numba first loads its numpy support (``numba.np.arraymath``) it imports
    ``scipy.linalg.cython_blas`` only to decide whether ``np.correlate`` and
    ``np.convolve`` may call BLAS; agridem's kernels call no BLAS. Loading numba's
    numpy support here, with that one import refused, makes those two functions use
    numba's own loop and leaves everything else as it is: ``np.dot`` and
    ``np.linalg`` in jitted code import BLAS themselves when they are compiled, and
    ``import scipy.linalg`` works as before; the results are the same
    (docs/performance.md). Nothing is done when numba's
    numpy support or scipy's BLAS is loaded already; ``AGRIDEM_NUMBA_BLAS=1`` keeps
    numba's probe.
    """
    name = "scipy.linalg.cython_blas"
    if (os.environ.get("AGRIDEM_NUMBA_BLAS") == "1" or "numba.np.arraymath" in sys.modules
            or name in sys.modules):
        return
    sys.modules[name] = None  # an import of it now raises ImportError
    try:
        import numba.np.arraymath  # noqa: F401
    finally:
        if name in sys.modules and sys.modules[name] is None:
            del sys.modules[name]


def _run_the_code_that_is_cached() -> None:
    """Make a kernel run its own copies of its callees, as a process loading it from the cache does.

    numba links every callee it compiles into each caller's LLVM module as a weak
    (``linkonce_odr``) copy, optimised with the caller, and also keeps the callee's own
    compiled code. At run time a weak symbol resolves to the first definition loaded: in
    the process that compiles, the callee's own code (loaded when it was compiled); in a
    process that loads the caller from the cache, the caller's copy. Under the hot loops'
    fast-math flags (``engine.kernels.flat.FAST``: contraction to FMA) the copies round
    differently, so the two kinds of process gave different bits (docs/performance.md).
    Giving the copies internal linkage once the caller's module is optimised makes every
    caller call its own copies in every process; the module that other callers link in
    is made first, as numba makes it. Nothing else changes: the machine code is the code
    that processes loading from the cache ran before.
    """
    try:
        import llvmlite.binding as ll
        from numba.core.codegen import CPUCodeLibrary
    except ImportError:  # pragma: no cover - numba's layout changed
        return
    optimise = getattr(CPUCodeLibrary, "_optimize_final_module", None)
    if optimise is None or getattr(optimise, "_agridem", False):
        return

    def _optimize_final_module(self):
        optimise(self)
        mod = self._final_module
        if self._shared_module is None:
            # What numba's _get_module_for_linking makes: this library's own functions
            # become weak for the callers that link it in.
            shared = mod.clone()
            for fn in shared.functions:
                if not fn.is_declaration and fn.linkage == ll.Linkage.external:
                    fn.linkage = "linkonce_odr"
            self._shared_module = shared
        for fn in mod.functions:
            if not fn.is_declaration and fn.linkage == ll.Linkage.linkonce_odr:
                fn.linkage = "internal"

    _optimize_final_module._agridem = True
    CPUCodeLibrary._optimize_final_module = _optimize_final_module


_use_source_keyed_numba_cache()
_prefer_openmp_threads()
_return_freed_blocks()
_skip_numba_blas_probe()
_run_the_code_that_is_cached()
