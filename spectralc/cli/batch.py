"""Batch plumbing shared by ``encode`` and ``decode``: output names, collisions, the per-input loop.

One process handles many inputs, so start-up (imports, compiled kernels)
is paid once: this is the way to run spectralc over a folder or from a
Makefile. Output names follow gzip: next to the input with the new
extension unless ``-o FILE`` or ``-d DIR`` says otherwise.
"""

from __future__ import annotations

import contextlib
import os
import traceback

import click

from ..errors import ParameterError, SpectralcError
from . import common, schema


def default_name(path: str, extension: str) -> str:
    """``path`` with its extension replaced by ``extension`` (``"bunny.obj", ".spc"`` → ``"bunny.spc"``)."""
    return os.path.splitext(path)[0] + extension


def output_paths(inputs, output, output_dir, extension):
    """The output path of every input, checked before any work is done.

    Parameters
    ----------
    inputs : sequence of str
        Input paths; ``-`` is stdin.
    output : str or None
        ``-o``: the one output file (``-`` for stdout); one input only.
    output_dir : str or None
        ``-d``: the folder for outputs named after the inputs.
    extension : str
        Extension of a derived name, with its dot (``".spc"``).

    Returns
    -------
    list of str
        One path per input, in input order.

    Raises
    ------
    ParameterError
        ``-o`` with ``-d``, ``-o`` with several inputs, stdin without a name
        to derive one from, two inputs that would write the same file, or an
        output that is one of the inputs.

    Examples
    --------
    >>> output_paths(["a/bunny.obj", "horse.ply"], None, None, ".spc")
    ['a/bunny.spc', 'horse.spc']
    >>> output_paths(["a/bunny.obj"], None, "out", ".spc")
    ['out/bunny.spc']
    """
    inputs = list(inputs)
    if output and output_dir:
        raise ParameterError("give -o FILE or -d DIR, not both")
    if output and len(inputs) > 1:
        raise ParameterError("several inputs need -d DIR (or neither -o nor -d: outputs go next to the inputs), "
                             "not -o")
    if output:
        targets = [output]
    elif output_dir:
        targets = [os.path.join(output_dir, default_name(os.path.basename(p) if p != "-" else "stdin", extension))
                   for p in inputs]
    else:
        if "-" in inputs:
            raise ParameterError("stdin has no name to derive the output's from: give -o FILE (or -o - for stdout)")
        targets = [default_name(p, extension) for p in inputs]
    _refuse_collisions(inputs, targets, derived=not output)
    return targets


def _refuse_collisions(inputs, targets, derived):
    real_inputs = {os.path.realpath(p): p for p in inputs if p != "-"}
    seen = {}
    for path, target in zip(inputs, targets):
        if target == "-":
            continue
        real = os.path.realpath(target)
        if real in seen:
            raise ParameterError(f"{seen[real]} and {path} would both be written to {target}; "
                                 "give them different -d folders or encode them in separate runs")
        seen[real] = path
        if derived and real in real_inputs:
            raise ParameterError(f"{path}: the output name {target} is the input {real_inputs[real]}; "
                                 "name the output with -o or -d")


def prepare_output_dir(output_dir) -> None:
    """Create ``-d``'s folder (only once every argument has been checked)."""
    if output_dir:
        try:
            os.makedirs(output_dir, exist_ok=True)
        except OSError as exc:
            raise SpectralcError(f"{output_dir}: cannot create the folder ({exc.strerror or exc})") from None


def map_inputs(func, items, settings, jobs, scheduler=None):
    """Yield ``(item, func(item, settings) or the exception it raised)`` per item, in order.

    With ``jobs > 1`` the items run in that many processes, each with one
    eigensolver worker unless ``settings["workers"]`` says otherwise. With
    ``scheduler`` (a dask scheduler address) they run on its workers instead,
    or, for a single item, here with its patches solved on the workers.
    """
    if scheduler is not None and len(items) > 1:
        from .. import cluster

        with cluster.connect(scheduler) as client:
            yield from _map_on(cluster.executor(client, directory=os.getcwd()), func, items, settings)
        return
    if jobs <= 1 or len(items) <= 1:
        for item in items:
            with patches_on_scheduler(scheduler):
                result = _call(func, item, settings)
            yield item, result
        return
    from .. import process_pool

    calls = [(func, item, _worker_settings(settings)) for item in items]
    with contextlib.closing(process_pool.ordered_results(_call, calls, jobs)) as results:
        yield from _report_progress(items, results, settings)


def _worker_settings(settings):
    """The settings of a file run in a worker: no bar of its own, one eigensolver process unless told."""
    return dict(settings, progress=False, workers=settings.get("workers") or 1)


def _map_on(executor, func, items, settings):
    """``map_inputs`` on an executor (a dask cluster's)."""
    futures = [executor.submit(_call, func, item, _worker_settings(settings)) for item in items]
    yield from _report_progress(items, (future.result() for future in futures), settings)


def _report_progress(items, results, settings):
    """Yield ``(item, result)`` in order, with a bar counting the files done."""
    with common.progress_bar(settings.get("progress"), "files", unit="file") as bar:
        for done, (item, result) in enumerate(zip(items, results), 1):
            if bar:
                bar(done, len(items))
            with bar.paused() if bar else contextlib.nullcontext():
                yield item, result


@contextlib.contextmanager
def patches_on_scheduler(address):
    """Solve the patches of the block on the dask cluster at ``address``; nothing if ``None``."""
    if address is None:
        yield
        return
    from .. import cluster, transform

    with cluster.connect(address) as client, transform.patches_on(cluster.executor(client)):
        yield


def _call(func, item, settings):
    try:
        return func(item, settings)
    except SpectralcError as exc:
        return exc
    except (KeyboardInterrupt, SystemExit, MemoryError):
        raise
    except Exception as exc:  # a bug: keep its traceback for --debug, also across processes
        exc.traceback_text = traceback.format_exc()
        return exc


def run(command, func, items, settings, jobs, as_json, report, quiet=False, scheduler=None):
    """Run ``func`` on every ``(input, output)`` item and report each result or failure.

    A failure is one line on stderr naming the input (and, with ``as_json``,
    an error record on stdout); the other inputs still run. ``report`` prints
    the text report of a successful result (a :func:`schema.record`), which
    ``as_json`` prints instead.

    Raises
    ------
    SpectralcError
        The only input failed (exit code 2).
    SystemExit
        With code 1 when some of several inputs failed, 3 when one hit a bug.
    """
    if len(items) > 1 or scheduler:
        common.ensure_kernels(quiet)  # before the workers start, so that they load, not compile
    else:
        common.note_compiles(quiet)  # a small mesh runs its kernels without numba: compile only if it must
    failed = internal = 0
    for (path, target), result in map_inputs(func, items, settings, jobs, scheduler):
        if not isinstance(result, BaseException):
            if as_json:
                common.emit_json(result)
            else:
                report(result)
            continue
        is_bug = not isinstance(result, SpectralcError)
        message = common.internal_message(result) if is_bug else common.naming(path, result)
        code = common.EXIT_INTERNAL if is_bug else (common.EXIT_ERROR if len(items) == 1
                                                    else common.EXIT_SOME_FAILED)
        if as_json:
            common.emit_json(schema.error_record(command, path, target, message, code))
        if len(items) == 1:
            if is_bug:
                raise result
            raise SpectralcError(message) from result  # the cause keeps the traceback for --debug
        common.print_traceback(result)
        click.echo(f"spectralc: error: {message}", err=True)
        failed += 1
        internal += is_bug
    if internal:
        raise SystemExit(common.EXIT_INTERNAL)
    if failed:
        raise SystemExit(common.EXIT_SOME_FAILED)
