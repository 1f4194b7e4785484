"""How the compiled kernels are compiled: two settings that make them 2-3x faster than
numba's defaults.

- A call between numba-compiled functions passes each array with its reference count
  (atomic increments and decrements), which costs more than the arithmetic of a small
  kernel: inlined at numba's IR level, two RK4 steps take 0.30 µs instead of 0.68 µs. So the
  per-vehicle kernels are `@kernel` (inlined into whatever calls them, still callable from
  Python) and only the loops that Python calls are `@vehicle_loop` or `@thread_loop`.
- numba's default error model is Python's: every division checks its divisor for zero to
  raise ZeroDivisionError. With the numpy model a division by zero gives inf or NaN, which
  the divergence rule (`offline.failure_code`) and the FDI's observability checks handle.
  The kernels a loop inlines take the loop's model.

`thread_loop`s spread a batch's vehicles over the cores: compiled without the GIL, each takes
a range of vehicles `lo..hi` and `on_threads` runs contiguous shares of them on a pool of
threads (one per core, `set_threads`). They replaced numba's `prange`: its parallel passes,
on a body that inlines a vehicle's whole flight, took most of the batch loop's compile time
(~190 s of 210 s cold; ~70 s now) for no speed a thread pool does not give (measured at
N = 100-1000, ideal and on sensors), and its OpenMP threads aborted a forked process.

Arrays travel in tuples so that no kernel takes more than a dozen arguments (`CoreState`, a
NamedTuple, whole; the batch loops' bundles). The kernels read their state as `cs[CS_INTEG]`:
in a prange body numba (0.68) dropped writes to an array taken from a tuple by attribute
(`cs.integ`) or by unpacking that nothing after them in the body read (numba issues 5872,
7135, 10338), and a constant index keeps them safe in any loop. A NamedTuple argument
costs ~2 µs a call to type (numba types it in Python, a plain tuple in C): the calls Python
makes every period pass `tuple(state)`.

Numba's disk cache keys each function on its own file only, so a loop that inlined a kernel
from another file would run the old kernel after that file changed. The cache therefore lives
in a directory named by a hash of every file the kernels are made of (`kernel_sources`): this
file, every module that uses its decorators, and every project module those take an
UPPER_CASE name from (numba freezes global constants into the compiled code). A change
anywhere there compiles afresh, and the same sources share one cache. NUMBA_CACHE_DIR, if set,
wins.
"""
import hashlib
import os
import re
import threading
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numba
from numba import njit

_ROOT = Path(__file__).resolve().parents[2]
_PACKAGES = ("firmware_py", "sim_bridge", "gcs_scripts")
_USES_JIT = "from firmware_py.core.jit import"
_FROM_IMPORT = re.compile(r"^[ \t]*from ((?:firmware_py|sim_bridge|gcs_scripts)[\w.]*) import (\([^)]*\)|[^\n]*)",
                          re.MULTILINE)


def _module_file(module: str) -> Path | None:
    base = _ROOT.joinpath(*module.split("."))
    for f in (base.with_suffix(".py"), base / "__init__.py"):
        if f.is_file():
            return f
    return None


def kernel_sources() -> tuple[Path, ...]:
    """The files the compiled kernels are made of, found by reading the packages' sources."""
    texts = {f: f.read_text(encoding="utf-8") for pkg in _PACKAGES for f in (_ROOT / pkg).rglob("*.py")}
    users = [f for f, text in texts.items() if _USES_JIT in text]
    out = {Path(__file__).resolve(), *users}
    for f in users:
        for module, names in _FROM_IMPORT.findall(texts[f]):
            if any(n.split(" as ")[0].strip().isupper() for n in names.strip("()").split(",")):
                if (source := _module_file(module)) is not None:
                    out.add(source)
    return tuple(sorted(out))


KERNEL_SOURCES = kernel_sources()


def _cache_dir() -> str:
    h = hashlib.sha256()
    for f in KERNEL_SOURCES:
        h.update(f.relative_to(_ROOT).as_posix().encode())
        h.update(f.read_bytes())
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "aftc-sitl" / "numba"
    return str(base / h.hexdigest()[:16])


if not os.environ.get("NUMBA_CACHE_DIR"):
    numba.config.CACHE_DIR = _cache_dir()


def _inline_without_copies() -> None:
    """numba's inliner (`inline="always"`) builds a callee's IR afresh at each call site, then
    deep-copies it twice, block by block, each block copying the whole scope with it (numba
    issues 8989, 9204; numba-cuda PR 689 removes the copies): on our nested kernels that
    copying was half of all compile time. A fresh IR needs no copy, so during inline_function
    the module's deepcopy is the identity (only there; inline_ir's other callers keep it).
    The compiled code is the same. AFTC_NUMBA_STOCK_INLINE=1 keeps numba's own."""
    from numba.core import inline_closurecall as icc
    worker = icc.InlineWorker
    if os.environ.get("AFTC_NUMBA_STOCK_INLINE") or getattr(worker, "_aftc_patched", False):
        return

    class _NoCopy:
        @staticmethod
        def deepcopy(x, memo=None):
            return x

    stock = worker.inline_function

    def inline_function(self, caller_ir, block, i, function, arg_typs=None):
        callee_ir = self.run_untyped_passes(function)
        real, icc.copy = icc.copy, _NoCopy
        try:
            return self.inline_ir(caller_ir, block, i, callee_ir, function.__code__.co_freevars, arg_typs=arg_typs)
        finally:
            icc.copy = real

    inline_function.__doc__ = stock.__doc__
    worker.inline_function = inline_function
    worker._aftc_patched = True


_inline_without_copies()

kernel = njit(cache=True, inline="always", error_model="numpy")
# A kernel too large to inline (the estimator's predict and fusions, ~1-4 µs of work each):
# compiled once and called, its call overhead (~0.3 µs) small next to its work, where inlining
# it into every caller multiplied the compile time (the batch estimator loop: 166 s).
big_kernel = njit(cache=True, error_model="numpy")
vehicle_loop = njit(cache=True, error_model="numpy")
thread_loop = njit(cache=True, nogil=True, error_model="numpy")

_local = threading.local()          # per thread, as a Dask worker runs its tasks in threads
_pool_lock = threading.Lock()
_pools: dict[int, ThreadPoolExecutor] = {}    # by size, never shut down: one in use stays valid


def threads() -> int:
    """How many threads this thread's `on_threads` calls use (default: one per core)."""
    return getattr(_local, "threads", None) or os.cpu_count() or 1


def set_threads(k: int) -> None:
    """This thread's `on_threads` calls on k threads (1 in a campaign's or tuning's worker
    process: the workers fill the cores)."""
    if k < 1:
        raise ValueError(f"threads must be >= 1, not {k}")
    _local.threads = k


def on_threads(loop, n: int, *args) -> None:
    """loop(lo, hi, *args) over items 0..n-1, contiguous shares of them on up to `threads()`
    threads (a `thread_loop`, which runs without the GIL); exceptions propagate."""
    k = min(n, threads())
    if k <= 1:
        loop(0, n, *args)
        return
    with _pool_lock:
        if k not in _pools:
            _pools[k] = ThreadPoolExecutor(max_workers=k, thread_name_prefix="aftc-loop")
        pool = _pools[k]
    bounds = [n * j // k for j in range(k + 1)]
    for f in [pool.submit(loop, bounds[j], bounds[j + 1], *args) for j in range(k)]:
        f.result()
