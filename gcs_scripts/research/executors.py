"""Where many flights run: local worker processes or a Dask distributed cluster, as a
`concurrent.futures.Executor`, for `aftc campaign` and `aftc tune` alike (--workers, --cluster).
"""
from __future__ import annotations

import argparse
import concurrent.futures as cf
import contextlib
import multiprocessing
import os

from firmware_py.errors import UserError
from gcs_scripts.cli.arg_types import positive_int


def local_executor(workers: int | None = None, preload: tuple[str, ...] = ()) -> cf.Executor:
    """One process per core (or `workers`); tasks run numba single-threaded in them."""
    # A fork server that imported the simulator once starts each worker without re-importing
    # it (and never forks a process that runs threads).
    ctx = multiprocessing.get_context("forkserver")
    ctx.set_forkserver_preload(list(preload))
    return cf.ProcessPoolExecutor(max_workers=workers or os.cpu_count() or 1, mp_context=ctx)


def set_task_threads(numba_threads: int | None) -> None:
    """A task's compiled loops on this many threads (None: leave the setting). 1 in a worker:
    the workers fill the cores. The setting is per thread (jit.set_threads), and Dask runs
    tasks in threads, so each task sets it."""
    if numba_threads is not None:
        from firmware_py.core.jit import set_threads
        set_threads(numba_threads)


def dask_executor(address: str, timeout_s: float = 20.0):
    """(client, executor) for a Dask distributed scheduler at address."""
    from distributed import Client
    client = Client(address, timeout=timeout_s)
    return client, client.get_executor()


def add_executor_options(p: argparse.ArgumentParser, local_default: str) -> None:
    p.add_argument("--workers", type=positive_int, default=None, metavar="N",
                   help=f"local worker processes (default: {local_default})")
    p.add_argument("--cluster", metavar="ADDRESS", help="a Dask distributed scheduler, e.g. tcp://host:8786")


@contextlib.contextmanager
def executor_from(args, *, local_by_default: bool, preload: tuple[str, ...] = ()):
    """The executor the options ask for (None: fly in this process); a bad choice is a UserError."""
    if args.workers is not None and args.cluster:
        raise UserError("--workers is for local processes; a --cluster has its own workers")
    if args.cluster:
        try:
            client, executor = dask_executor(args.cluster)
        except ImportError:
            raise UserError("--cluster needs dask: pip install 'aftc-sitl[cluster]'") from None
        except (OSError, TimeoutError) as e:
            raise UserError(f"--cluster {args.cluster}: {e}") from None
        try:
            with executor:
                yield executor
        finally:
            client.close()
    elif args.workers is not None or local_by_default:
        with local_executor(args.workers, preload) as executor:
            yield executor
    else:
        yield None
