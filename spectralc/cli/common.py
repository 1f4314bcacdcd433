"""Shared plumbing of the subcommands: input reading, durable atomic output, error reporting.

Exit codes (documented in ``spectralc --help`` and the README):
0 success, 1 some of several inputs failed, 2 usage or input error,
3 internal error (a bug in spectralc), 130 interrupted.

The library is imported inside the functions that need it, so that
``--help``, ``info`` and argument errors start fast.
"""

from __future__ import annotations

import contextlib
import functools
import json
import os
import signal
import sys
import tempfile
import threading
import traceback

import click

from ..errors import InternalError, SpectralcError

EXIT_OK, EXIT_SOME_FAILED, EXIT_ERROR, EXIT_INTERNAL, EXIT_INTERRUPTED = 0, 1, 2, 3, 130

#: Environment variable that turns on tracebacks (``--debug`` sets it, so worker processes see it too).
DEBUG_ENV = "SPECTRALC_DEBUG"

#: What ``--format``/``--output-format`` accept; the same tuple as ``mesh_io.FORMATS`` (a test checks),
#: spelled out here so that building the options does not import numpy.
MESH_FORMATS = ("obj", "ply", "off", "stl")

BUG_NOTE = "this is a bug in spectralc, please report it (rerun with --debug for the traceback)"


def debug_enabled() -> bool:
    """True when ``SPECTRALC_DEBUG`` is set to anything but empty or ``0`` (or ``--debug`` was given)."""
    return os.environ.get(DEBUG_ENV, "").strip().lower() not in ("", "0", "false", "no")


def fail(message: str, code: int = EXIT_ERROR):
    """Print ``spectralc: error: MESSAGE`` on stderr and exit."""
    click.echo(f"spectralc: error: {message}", err=True)
    sys.exit(code)


def warn(message: str) -> None:
    click.echo(f"spectralc: warning: {message}", err=True)


def note(message: str) -> None:
    """An informative line on stderr (not a warning: nothing is wrong)."""
    click.echo(f"spectralc: {message}", err=True)


def one_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__


def internal_message(exc: BaseException) -> str:
    """The one-line report of an exception that is a bug of ours, not of the input."""
    kind = "internal error" if isinstance(exc, InternalError) else f"internal error: {type(exc).__name__}"
    return f"{kind}: {one_line(exc)}; {BUG_NOTE}"


def print_traceback(exc: BaseException) -> None:
    """With debugging on, the traceback of ``exc`` (also one raised in a worker process) on stderr."""
    if not debug_enabled():
        return
    remote = getattr(exc, "traceback_text", None)
    click.echo(remote or "".join(traceback.format_exception(exc)), err=True, nl=False)


def guarded(func):
    """Turn errors into a one-line message and an exit code, never a traceback (unless debugging).

    A :class:`SpectralcError` is the user's (exit 2); anything else is a bug
    of ours (exit 3) and the message says so.
    """

    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        try:
            return func(*args, **kwargs)
        except SpectralcError as exc:
            print_traceback(exc)
            fail(one_line(exc))
        except KeyboardInterrupt:
            click.echo("spectralc: interrupted", err=True)
            sys.exit(EXIT_INTERRUPTED)
        except MemoryError:
            fail("out of memory")
        except (click.exceptions.Exit, click.exceptions.Abort, click.ClickException, SystemExit):
            raise
        except Exception as exc:
            print_traceback(exc)
            fail(internal_message(exc), EXIT_INTERNAL)

    return wrapper


def read_mesh(path: str, file_type: str | None, **options):
    """Read a mesh (a :class:`spectralc.mesh_io.Mesh`) from a path or ``-`` (stdin, which needs ``file_type``).

    ``options`` go to :func:`spectralc.mesh_io.read` (``keep_unreferenced``).
    """
    from .. import mesh_io

    if path == "-":
        return mesh_io.read(sys.stdin.buffer.read(), file_type=file_type, **options)
    if not os.path.exists(path):
        raise SpectralcError(f"{path}: no such file")
    if os.path.isdir(path):
        raise SpectralcError(f"{path}: is a directory, not a mesh file")
    try:
        return mesh_io.read(path, file_type=file_type, **options)
    except SpectralcError as exc:
        if one_line(exc).startswith(f"{path}:"):
            raise  # as raised, with what it carries (a LinesOnlyError's polylines)
        raise type(exc)(naming(path, exc)) from exc


def naming(path: str, exc: BaseException) -> str:
    """The one-line message of ``exc``, prefixed with ``path`` unless it already names it."""
    msg = one_line(exc)
    return msg if msg.startswith(f"{path}:") else f"{path}: {msg}"


def read_bytes(path: str) -> bytes:
    """The bytes of a file or of stdin (``-``); a missing or unreadable file is a :class:`SpectralcError`."""
    if path == "-":
        return sys.stdin.buffer.read()
    if os.path.isdir(path):
        raise SpectralcError(f"{path}: is a directory")
    try:
        with open(path, "rb") as fh:
            return fh.read()
    except OSError as exc:
        raise SpectralcError(f"{path}: {exc.strerror or exc}") from None


def check_writable(path: str, force: bool) -> None:
    """Refuse, before any work is done, an output that exists (without ``force``) or cannot be created."""
    if path == "-":
        return
    if os.path.isdir(path):
        raise SpectralcError(f"{path} is a directory")
    if os.path.lexists(path) and not force:
        raise SpectralcError(f"{path} exists (use --force to overwrite)")
    directory = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(directory):
        raise SpectralcError(f"{path}: directory {directory} does not exist")
    if not os.access(directory, os.W_OK):
        raise SpectralcError(f"{path}: directory {directory} is not writable")


def new_file_mode() -> int:
    """The permission bits a plain ``open(path, "w")`` would give a new file: ``0o666 & ~umask``."""
    # The umask can only be read by setting it; set it straight back.
    umask = os.umask(0o022)
    os.umask(umask)
    return 0o666 & ~umask


def write_atomic(path: str, data: bytes, force: bool = False) -> None:
    """Write ``data`` to ``path`` durably and atomically; ``-`` is stdout.

    The bytes go to a temporary file in the same directory, which is flushed
    to disk (``fsync``) and renamed over ``path``; the directory is then
    synced so that the rename itself survives a crash, as rsync and git do.
    An interrupted or failed write leaves no partial file behind. A new file
    gets the mode ``open()`` would give it (``0o666 & ~umask``); an
    overwritten file keeps its mode, as ``cp`` and ``gzip`` do.
    """
    if path == "-":
        sys.stdout.buffer.write(data)
        sys.stdout.buffer.flush()
        return
    check_writable(path, force)
    directory = os.path.dirname(os.path.abspath(path))
    try:
        mode = os.stat(path).st_mode & 0o7777
    except OSError:
        mode = new_file_mode()
    try:
        fd, tmp = tempfile.mkstemp(prefix=".spectralc-", suffix=".tmp", dir=directory)
    except OSError as exc:
        raise SpectralcError(f"{path}: cannot write ({exc.strerror or exc})") from None
    try:
        with os.fdopen(fd, "wb") as fh:
            os.fchmod(fh.fileno(), mode)  # mkstemp creates 0600 whatever the umask
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException as exc:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        if isinstance(exc, OSError):
            raise SpectralcError(f"{path}: cannot write ({exc.strerror or exc})") from None
        raise
    sync_directory(directory)


def sync_directory(directory: str) -> None:
    """``fsync`` a directory, so that a rename in it is on disk (a no-op where directories cannot be opened)."""
    try:
        fd = os.open(directory, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass  # some file systems refuse fsync on a directory; the data itself is synced
    finally:
        os.close(fd)


def output_format(path: str, explicit: str | None) -> str:
    """The mesh format to write: ``explicit``, else the one ``path``'s extension names."""
    from .. import mesh_io

    fmt = explicit or mesh_io.format_from_name(path)
    if fmt is None:
        raise SpectralcError(
            f"cannot tell the output format of {path!r}; use .obj/.ply/.off/.stl or --output-format"
        )
    return fmt


def emit_json(obj) -> None:
    """One JSON object on one line of stdout (build ``obj`` with :mod:`spectralc.cli.schema`)."""
    click.echo(json.dumps(obj, sort_keys=True, allow_nan=False))


def report_dropped(mesh, name: str, dropped=None) -> None:
    """Say on stderr what reading ``mesh`` dropped, repaired or merged (nothing when the file was plain).

    ``dropped`` names what the command does not carry (default: everything
    but positions and triangles, ``mesh.dropped``).
    """
    for message in mesh.warnings:
        warn(f"{name}: {message}")
    if dropped is None and mesh.dropped:
        warn(f"{name}: dropped {', '.join(mesh.dropped)} (the output carries positions and triangles only)")
    elif dropped:
        warn(f"{name}: dropped {', '.join(dropped)} (not carried by spectralc)")
    if mesh.unreferenced:
        warn(f"{name}: dropped {mesh.unreferenced} unreferenced vertices (no face uses them)")
    if mesh.merged:
        note(f"{name}: merged {mesh.merged} vertices that share a position with another "
             "(STL corners, split seams); the output has the merged vertex count")


def ensure_kernels(quiet: bool) -> None:
    """Compile the connectivity kernels if their cache is missing or stale, saying so unless ``quiet``.

    It happens once per installation (and after an upgrade); without the
    note, the first encode would sit silent for 10-20 s.
    """
    from .. import connectivity

    if connectivity.kernels_ready():
        return
    with compiling(quiet):
        connectivity.compile_kernels()


@contextlib.contextmanager
def compiling(quiet: bool):
    """Around a compile of the kernels: say so unless ``quiet``, and hold Ctrl-C (:func:`interrupts_deferred`)."""
    if not quiet:
        note("compiling the connectivity kernels (once per installation, 10-20 s)...")
    with interrupts_deferred():
        yield


def note_compiles(quiet: bool) -> None:
    """Have a compile that a big input starts later (a small one runs its kernels without numba) do the same."""
    from .. import connectivity

    connectivity.while_compiling(lambda: compiling(quiet))


@contextlib.contextmanager
def interrupts_deferred():
    """Hold Ctrl-C until the block ends, then raise it.

    numba does not let a KeyboardInterrupt through its compiler: raised in a
    compile, it came out as a typing error of the kernel being compiled
    (reported as a bug of ours) or was swallowed in an LLVM callback and the
    encode carried on, depending on the moment. A compile takes seconds and
    happens once per installation, so it finishes first.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    received = []
    previous = signal.signal(signal.SIGINT, lambda signum, frame: received.append(signum))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
    if received:
        raise KeyboardInterrupt


format_option = click.option(
    "--format", "input_format", type=click.Choice(MESH_FORMATS), default=None,
    help="Input mesh format, when it cannot be told from the name (e.g. stdin).",
)
output_format_option = click.option(
    "--output-format", type=click.Choice(MESH_FORMATS), default=None,
    help="Output mesh format, when it cannot be told from the name (e.g. -o -).",
)
force_option = click.option("--force", "-f", is_flag=True, help="Overwrite an existing output file.")
json_option = click.option("--json", "as_json", is_flag=True,
                           help="Print the report as JSON on stdout (one object per input; docs/json.md).")
quiet_option = click.option("--quiet", "-q", is_flag=True, help="No report line, notes, warnings or progress bar.")
scheduler_option = click.option(
    "--scheduler", metavar="ADDRESS", default=None,
    help="Run on the dask.distributed scheduler at ADDRESS (tcp://host:port): several inputs are spread over "
         "its workers (instead of --jobs), one input's patches are. Workers need the same files at the same "
         "paths (a shared filesystem).",
)
verbose_option = click.option("-v", "--verbose", is_flag=True, help="Also print the time spent in each stage.")


def stderr_is_terminal() -> bool:
    try:
        return sys.stderr.isatty()
    except (AttributeError, ValueError):
        return False


@contextlib.contextmanager
def progress_bar(enabled, description, unit="patch"):
    """A tqdm bar on stderr, as a callable ``update(done, total)``; ``None`` when disabled.

    The total is the one the library reports with each update (the real
    patch count, known only once the mesh is partitioned), never a guess.
    """
    if not enabled:
        yield None
        return
    from tqdm import tqdm

    with tqdm(total=None, desc=description, file=sys.stderr, leave=False, unit=unit) as bar:
        def update(done, total=None):
            if total is not None and bar.total != total:
                bar.total = total
                bar.refresh()
            bar.update(done - bar.n)

        update.set_postfix_str = bar.set_postfix_str
        # A context in which other lines may be printed on stderr.
        update.paused = functools.partial(tqdm.external_write_mode, file=sys.stderr)
        yield update
