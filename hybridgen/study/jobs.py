"""The one job runner of the studies and the design: runs on a generated package, locally or on Dask.

A *job* is any picklable value; a *job function* ``fn(job, pkg) -> result`` is a module-level
function (so that it pickles by reference) that runs one job on a loaded
:class:`~hybridgen.runtime.package.Package`.  A :class:`Runner` owns the workers of one package:

* locally, a process pool started once, every worker loading the package once
  (``workers=1``, or one job: in this process);
* on Dask (a :class:`DaskExecutor`), the package folder packed once
  (:func:`package_blob`), scattered to every worker, and unpacked and loaded once per worker
  process (:func:`remote_package`).

Jobs go to the workers in chunks, and the results come back in the order of the jobs.  With a
``stop`` predicate the runs end after the first chunk that holds a result it accepts (the
curtailed sampling of :func:`hybridgen.design.validate.validate`); the chunk size is then the
caller's, so the stopping point does not depend on the number of workers.

The executors (:class:`LocalExecutor`, :class:`DaskExecutor`, :func:`make_executor`) only say
*where* jobs run; a Runner does the running for :func:`hybridgen.study.sweep.sweep`,
:func:`hybridgen.design.validate.validate` and :func:`hybridgen.design.tune.tune` alike.
"""

from __future__ import annotations

import hashlib
import io
import os
import tarfile
import tempfile
from concurrent.futures import ProcessPoolExecutor

from hybridgen.runtime import load

__all__ = ["Runner", "Executor", "LocalExecutor", "DaskExecutor", "make_executor", "run_jobs", "package_blob",
           "remote_package"]

_PKG = None


def _init_worker(folder):
    global _PKG
    _PKG = load(folder)


def _chunk(fn, jobs):
    return [fn(j, _PKG) for j in jobs]


def _dask_chunk(fn, blob, jobs):
    pkg = remote_package(blob)
    return [fn(j, pkg) for j in jobs]


# --------------------------------------------------------------------------- where jobs run
class Executor:
    """Where jobs run (:class:`LocalExecutor`, :class:`DaskExecutor`); a :class:`Runner` runs them."""

    def map(self, folder: str, jobs: list, fn) -> list:
        """Results of ``jobs`` on the package in ``folder``, in order.

        Parameters
        ----------
        folder : str
            The generated and built package.
        jobs : list
            The jobs.
        fn : callable
            The job function, e.g. :func:`hybridgen.study.sweep.run_sweep_job`.

        Returns
        -------
        list
            One result per job.
        """
        return run_jobs(folder, jobs, self, fn=fn)


class LocalExecutor(Executor):
    """Jobs on a local process pool (``workers`` processes, default all cores; 1: in this process).

    Parameters
    ----------
    workers : int, optional
        Processes of the pool.
    """

    name = "local"

    def __init__(self, workers: int | None = None):
        self.workers = workers or os.cpu_count() or 1

    def close(self) -> None:
        """Nothing to release."""


class DaskExecutor(Executor):
    """Jobs on a Dask distributed cluster: ``address`` of a scheduler, or a new local cluster.

    The package folder is scattered to every worker once; jobs go in chunks of ``chunk``.
    Needs ``pip install 'hybridgen[cluster]'``.

    Parameters
    ----------
    address : str, optional
        A scheduler address (``tcp://host:8786``); None starts a :class:`distributed.LocalCluster`.
    client : distributed.Client, optional
        A client to use as it is (the caller closes it).
    chunk : int
        Jobs per Dask task.
    workers : int, optional
        Workers of a new local cluster (default: all cores).
    """

    name = "dask"

    def __init__(self, address: str | None = None, *, client=None, chunk: int = 50, workers: int | None = None):
        try:
            from distributed import Client, LocalCluster
        except ImportError as exc:  # pragma: no cover - optional extra
            from hybridgen.errors import TaskError
            raise TaskError("the Dask executor needs dask.distributed: pip install 'hybridgen[cluster]'",
                            "--executor") from exc
        self._own = client is None
        self._cluster = None
        if client is None:
            if address:
                client = Client(address)
            else:
                self._cluster = LocalCluster(n_workers=workers or os.cpu_count() or 1, threads_per_worker=1,
                                             processes=True, dashboard_address=None)
                client = Client(self._cluster)
        self.client = client
        self.chunk = max(1, int(chunk))

    @property
    def workers(self) -> int:
        """Workers the scheduler knows (at least 1)."""
        return len(self.client.scheduler_info().get("workers", {})) or 1

    def close(self) -> None:
        """Close the client (and the local cluster this executor started)."""
        if self._own:
            self.client.close()
            if self._cluster is not None:
                self._cluster.close()


def make_executor(spec=None, *, workers: int | None = None):
    """An executor from ``spec``.

    Parameters
    ----------
    spec : None, str or executor
        None or ``"local"`` (process pool), ``"dask"`` (a local Dask cluster), a scheduler
        address (``tcp://host:8786``), or an executor object (returned as it is).
    workers : int, optional
        Workers of a new pool or local cluster.

    Returns
    -------
    LocalExecutor or DaskExecutor
        The executor.
    """
    if spec is None or spec == "local":
        return LocalExecutor(workers)
    if hasattr(spec, "map"):
        return spec
    if spec == "dask":
        return DaskExecutor(workers=workers)
    return DaskExecutor(str(spec))


# --------------------------------------------------------------------------- the runner
class Runner:
    """The workers of every batch of jobs on one package (see the module docstring).

    Parameters
    ----------
    folder : str
        The generated and built package.
    fn : callable
        The job function ``fn(job, pkg) -> result``, defined at module level.
    executor : LocalExecutor, DaskExecutor, str or None
        Where the jobs run (:func:`make_executor`); a Dask client stays open (its executor owns it).
    workers : int, optional
        Processes of the local pool (default: the executor's, else all cores).
    """

    def __init__(self, folder: str, fn, executor=None, workers: int | None = None):
        self.folder = folder
        self.fn = fn
        self._executor = make_executor(executor, workers=workers)
        self._own = self._executor is not executor
        self.client = getattr(self._executor, "client", None)
        self._pool = None
        self._blob = None
        if self.client is not None:
            self._blob = self.client.scatter(package_blob(folder), broadcast=True)
            self.chunk = self._executor.chunk
            self.workers = self._executor.workers
        else:
            self.workers = workers or getattr(self._executor, "workers", None) or os.cpu_count() or 1
            self.chunk = None

    def _local(self):
        if self._pool is None:
            self._pool = ProcessPoolExecutor(self.workers, initializer=_init_worker, initargs=(self.folder,))
        return self._pool

    def run(self, jobs: list, stop=None, chunk: int | None = None, progress=None, budget=None) -> list:
        """Results of ``jobs`` in order (up to the first chunk with a ``stop`` result).

        Parameters
        ----------
        jobs : list
            The jobs.
        stop : callable, optional
            A predicate on one result; the runs end after the first chunk holding a result it accepts.
        chunk : int, optional
            Jobs per chunk (default: the Dask executor's, else about a quarter of the jobs per worker).
        progress : callable, optional
            Called with the number of results after every chunk (e.g. a
            :class:`hybridgen.study.progress.Progress`, which writes a line with an ETA).
        budget : hybridgen.study.progress.Budget, optional
            Checked after every chunk: when it is spent the other runs are cancelled and
            :class:`~hybridgen.errors.BudgetError` is raised.

        Returns
        -------
        list
            The results, in the order of ``jobs``.
        """
        if not jobs:
            return []
        size = chunk or self.chunk or max(1, len(jobs) // (4 * self.workers))
        chunks = [jobs[k:k + size] for k in range(0, len(jobs), size)]
        futures = None
        if self.client is not None:
            futures = self.client.map(_dask_chunk, [self.fn] * len(chunks), [self._blob] * len(chunks), chunks,
                                      pure=False)
        elif self.workers > 1 and len(jobs) > 1:
            ex = self._local()
            futures = [ex.submit(_chunk, self.fn, c) for c in chunks]
        else:
            pkg = load(self.folder)
        out = []
        for i, c in enumerate(chunks):
            part = futures[i].result() if futures is not None else [self.fn(j, pkg) for j in c]
            out.extend(part)
            if progress is not None:
                progress(len(out))
            if stop is not None and any(stop(r) for r in part):
                if futures is not None and i + 1 < len(futures):
                    self._cancel(futures[i + 1:])
                break
            if budget is not None and budget.expired and i + 1 < len(chunks):
                if futures is not None:
                    self._cancel(futures[i + 1:])
                budget.check(f"{len(out)} of {len(jobs)} runs done")
        return out

    def _cancel(self, futures) -> None:
        if self.client is not None:
            self.client.cancel(futures)
        else:
            for f in futures:
                f.cancel()

    def close(self) -> None:
        """Shut the process pool down, and an executor this runner made itself."""
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None
        if self._own:
            self._executor.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def run_jobs(folder: str, jobs: list, executor=None, workers: int | None = None, *, fn, progress=None) -> list:
    """Run ``jobs`` with a :class:`Runner` that lives for this one batch.

    Parameters
    ----------
    folder : str
        The generated and built package.
    jobs : list
        The jobs.
    executor : LocalExecutor, DaskExecutor, str or None
        Where they run (default: a local pool).
    workers : int, optional
        Processes of a local pool.
    fn : callable
        The job function, e.g. :func:`hybridgen.study.sweep.run_sweep_job`.
    progress : callable, optional
        Called with the number of results after every chunk (:meth:`Runner.run`).

    Returns
    -------
    list
        One result per job, in order.
    """
    with Runner(folder, fn, executor, workers) as runner:
        return runner.run(jobs, progress=progress)


# --------------------------------------------------------------------------- the package on Dask workers
def package_blob(folder: str) -> tuple[str, bytes]:
    """A package folder packed for Dask workers (:func:`remote_package` unpacks it).

    Parameters
    ----------
    folder : str
        A generated and built package (sources, spec.json and the built library; objects left out).

    Returns
    -------
    tuple of (str, bytes)
        ``(digest, tar.gz bytes)``; the digest (16 hex digits of the SHA-256) names the copy on a worker.
    """
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w:gz") as tar:
        for root, dirs, files in os.walk(folder):
            dirs.sort()
            for f in sorted(files):
                if f.endswith((".o", ".a")):
                    continue
                full = os.path.join(root, f)
                tar.add(full, arcname=os.path.relpath(full, folder))
    data = buf.getvalue()
    return hashlib.sha256(data).hexdigest()[:16], data


_REMOTE = {}


def remote_package(blob):
    """The package of a scattered blob on a Dask worker (extracted and loaded once per process).

    Parameters
    ----------
    blob : tuple of (str, bytes)
        :func:`package_blob` of the package.

    Returns
    -------
    hybridgen.runtime.package.Package
        The package loaded from a folder of the worker's temporary directory named by the digest.
    """
    digest, data = blob
    if digest not in _REMOTE:
        root = os.path.join(tempfile.gettempdir(), f"hybridgen-worker-{os.getpid()}-{digest}")
        if not os.path.isdir(root):
            tmp = root + ".part"
            os.makedirs(tmp, exist_ok=True)
            with tarfile.open(fileobj=io.BytesIO(data), mode="r:gz") as tar:
                tar.extractall(tmp, filter="data")
            os.replace(tmp, root)
        _REMOTE[digest] = load(root)
    return _REMOTE[digest]
