"""Where the independent solves (wavenumber reductions, section fields) run: local
processes by default, or a Dask cluster named by its scheduler address; the results are
the same."""
import multiprocessing
import os
from concurrent.futures import Executor, ProcessPoolExecutor
from contextlib import contextmanager

from .model import Model

# One BLAS thread per worker: the workers already fill the cores, and oversubscribed
# BLAS threads made two workers slower than one.
_SINGLE_THREAD = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


_WORKER_MODEL: Model | None = None


def set_worker_model(model: Model) -> None:
    """Give this process the model its tasks solve (the pools' initialiser)."""
    global _WORKER_MODEL
    _WORKER_MODEL = model


def worker_model() -> Model:
    return _WORKER_MODEL


def local_executor(model: Model, workers: int | None = None) -> ProcessPoolExecutor:
    """A process pool whose workers hold the assembled model."""
    workers = workers or os.cpu_count() or 1
    saved = {k: os.environ.get(k) for k in _SINGLE_THREAD}
    os.environ.update(_SINGLE_THREAD)
    try:
        # spawn: the children import numpy afresh and read the thread limits.
        pool = ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"),
                                   initializer=set_worker_model, initargs=(model,))
        pool.submit(int).result()  # start the workers while the limits are set
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    return pool


class DaskExecutor(Executor):
    """The wavenumber reductions on a Dask cluster: every worker receives the model once."""

    def __init__(self, model: Model, address: str):
        try:
            from distributed import Client
        except ImportError:
            raise ValueError("a Dask executor needs the 'distributed' package: pip install 'trackfmu[dask]'") from None
        try:
            self.client = Client(address, timeout="10s")
        except OSError as exc:
            raise ValueError(f"cannot reach the Dask scheduler at {address!r}: {exc}") from None
        self.client.run(set_worker_model, model)

    def submit(self, fn, /, *args, **kwargs):
        return self.client.submit(fn, *args, pure=False, **kwargs)

    def map(self, fn, *iterables, timeout=None, chunksize=1):
        futures = self.client.map(fn, *iterables, pure=False)
        for future in futures:  # in order, as Executor.map promises
            yield future.result(timeout=timeout)

    def shutdown(self, wait=True, *, cancel_futures=False):
        self.client.close()


def executor_for(model: Model, name: str | None):
    """'local' (or None): local processes; anything else: the address of a Dask scheduler."""
    if name in (None, "local"):
        return local_executor(model)
    return DaskExecutor(model, name)


@contextmanager
def solver_map(model: Model, executor: str | Executor | None):
    """The map that runs a model's solves: None, here (serially); an Executor whose workers
    already hold the model, as it is (left open, for work over several calls); a name, the
    pool of :func:`executor_for`, shut down on leaving."""
    if executor is None:
        set_worker_model(model)
        yield map
    elif isinstance(executor, Executor):
        yield executor.map
    else:
        pool = executor_for(model, executor)
        try:
            yield pool.map
        finally:
            pool.shutdown()
