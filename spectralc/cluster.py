"""Independent jobs on a dask.distributed cluster: the files of a batch, the patches of a mesh.

Both kinds of job already run through a :class:`concurrent.futures.Executor`
(a process pool on one machine); this module turns a scheduler address into
one whose calls run on the cluster's workers. It needs the optional extra
``pip install 'spectralc[distributed]'``.

Workers read and write files themselves, so every worker must see the
client's files at the same paths (a shared filesystem), and must run the same
spectralc and pymetis as the client (the partition, hence the bytes, depends
on them). Start a cluster with ``dask scheduler`` on one machine and
``dask worker tcp://HOST:8786 --nthreads 1 --nworkers auto`` on each of the
others: one thread per process, because LAPACK holds the GIL in scipy's
wrappers.

Examples
--------
>>> from spectralc import cluster, decode, transform
>>> with cluster.connect("tcp://10.0.0.5:8786") as client:  # doctest: +SKIP
...     with transform.patches_on(cluster.executor(client)):
...         V, F = decode(blob)   # the patches are solved on the workers
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import os
import socket
import threading

from .errors import SpectralcError

# Seconds to wait for the scheduler before giving up on it.
CONNECT_TIMEOUT = 10
INSTALL_HINT = "pip install 'spectralc[distributed]'"
# Calls that change the working directory of a worker process take turns.
_DIRECTORY_LOCK = threading.Lock()


@contextlib.contextmanager
def connect(address, timeout=None):
    """A ``distributed.Client`` of the scheduler at ``address``, closed on exit.

    Parameters
    ----------
    address : str
        ``tcp://host:port`` of a running ``dask scheduler``.
    timeout : float, optional
        Seconds to wait for the scheduler [:data:`CONNECT_TIMEOUT`].

    Raises
    ------
    SpectralcError
        When dask.distributed is not installed or the scheduler cannot be reached.
    """
    try:
        from distributed import Client
    except ImportError:
        raise SpectralcError(f"a dask scheduler needs dask.distributed ({INSTALL_HINT})") from None
    timeout = CONNECT_TIMEOUT if timeout is None else timeout
    try:
        client = Client(address, timeout=timeout, set_as_default=False)
    except (OSError, ValueError, TypeError) as exc:
        raise SpectralcError(f"cannot reach the dask scheduler at {address}: {exc}") from None
    try:
        try:
            # Without workers, the jobs would wait for ever.
            client.wait_for_workers(1, timeout=timeout)
        except TimeoutError:
            raise SpectralcError(
                f"the dask scheduler at {address} has no workers (start some with: dask worker {address})"
            ) from None
        yield client
    finally:
        client.close()


def executor(client, directory=None):
    """A ``concurrent.futures.Executor`` whose calls run on the workers of ``client``.

    Parameters
    ----------
    client : distributed.Client
    directory : str, optional
        Run every call in this directory, so that the relative paths of a
        batch mean on a worker what they mean here (the filesystem must be
        shared at the same path).

    Returns
    -------
    concurrent.futures.Executor
    """
    return _WorkerExecutor(client.get_executor(pure=False), directory)


class _WorkerExecutor(concurrent.futures.Executor):
    """``submit`` forwarded to a dask executor, each call run in ``directory``."""

    def __init__(self, inner, directory):
        self._inner = inner
        self._directory = directory

    def submit(self, fn, /, *args, **kwargs):
        if self._directory is None:
            return self._inner.submit(fn, *args, **kwargs)
        return self._inner.submit(_in_directory, self._directory, fn, *args, **kwargs)

    def shutdown(self, wait=True, *, cancel_futures=False):
        self._inner.shutdown(wait=wait)


def _in_directory(directory, fn, *args, **kwargs):
    """``fn(*args, **kwargs)`` with ``directory`` as the working directory (on a worker)."""
    with _DIRECTORY_LOCK:
        previous = os.getcwd()
        try:
            os.chdir(directory)
        except OSError:
            raise SpectralcError(
                f"{directory}: no such directory on worker {socket.gethostname()} "
                "(workers need the client's files at the same paths: a shared filesystem)"
            ) from None
        try:
            return fn(*args, **kwargs)
        finally:
            os.chdir(previous)
