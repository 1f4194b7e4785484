"""How the compiled kernels are compiled: two settings that make them 2-3x faster than
numba's defaults.

- A call between numba-compiled functions passes each array with its reference count
  (atomic increments and decrements), which costs more than the arithmetic of a small
  kernel: inlined at numba's IR level, two RK4 steps take 0.30 µs instead of 0.68 µs. So the
  per-vehicle kernels are `@kernel` (inlined into whatever calls them, still callable from
  Python) and only the loops that Python calls are `@vehicle_loop` or `@parallel_loop`.
- numba's default error model is Python's: every division checks its divisor for zero to
  raise ZeroDivisionError. With the numpy model a division by zero gives inf or NaN, which
  the divergence rule (`offline.failure_code`) and the FDI's observability checks handle.
  The kernels a loop inlines take the loop's model.

`parallel_loop` spreads a batch's vehicles over the cores (`prange`): its loop body, the
whole flight of one vehicle inlined, runs 2x faster than the same body in a plain loop (on
one core too; why was not pinned down) and compiles in ~40 s the first time. Its OpenMP threads do not survive a fork: pools of processes that use them
start their workers by forkserver (gcs_scripts/research/campaign.py).

Arrays travel in tuples so that no kernel takes more than a dozen arguments (`CoreState`, a
NamedTuple, whole; the batch loops' bundles). In a prange body numba (0.68) drops writes to an
array taken from a tuple by attribute (`cs.integ`) or by unpacking (`a, b = t`) that nothing
after them in the body reads: its dead-code elimination does not see that the array aliases an
argument (numba issues 5872, 7135, 10338; the scratch tuples, written and read within a period,
are safe). It does see it through a constant index, so the kernels a prange inlines read their
state as `cs[CS_INTEG]`, and the parallel loops unpack their bundles before the prange. A NamedTuple argument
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

kernel = njit(cache=True, inline="always", error_model="numpy")
# A kernel too large to inline (the estimator's predict and fusions, ~1-4 µs of work each):
# compiled once and called, its call overhead (~0.3 µs) small next to its work, where inlining
# it into every caller multiplied the compile time (the batch estimator loop: 166 s).
big_kernel = njit(cache=True, error_model="numpy")
vehicle_loop = njit(cache=True, error_model="numpy")
parallel_loop = njit(cache=True, parallel=True, error_model="numpy")
