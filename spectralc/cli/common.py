"""Shared plumbing of the subcommands: input reading, atomic output, error reporting.

Exit codes (documented in ``spectralc --help`` and the README):
0 success, 1 some of several inputs failed, 2 usage or input error.
"""

from __future__ import annotations

import contextlib
import functools
import json
import os
import sys
import tempfile

import click

from .. import mesh_io
from ..errors import SpectralcError

EXIT_OK, EXIT_SOME_FAILED, EXIT_ERROR = 0, 1, 2


def fail(message: str, code: int = EXIT_ERROR):
    """Print ``spectralc: error: MESSAGE`` on stderr and exit."""
    click.echo(f"spectralc: error: {message}", err=True)
    sys.exit(code)


def warn(message: str) -> None:
    click.echo(f"spectralc: warning: {message}", err=True)


def one_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__


def guarded(func):
    """Turn library errors into a one-line message and exit code 2, never a traceback."""

    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        try:
            return func(*args, **kwargs)
        except SpectralcError as exc:
            fail(one_line(exc))
        except KeyboardInterrupt:
            click.echo("spectralc: interrupted", err=True)
            sys.exit(130)
        except MemoryError:
            fail("out of memory")
        except (click.exceptions.Exit, click.exceptions.Abort, click.ClickException, SystemExit):
            raise
        except Exception as exc:  # a bug: still one line, but say it is ours
            fail(f"internal error: {type(exc).__name__}: {one_line(exc)}")

    return wrapper


def read_mesh(path: str, file_type: str | None) -> mesh_io.Mesh:
    """Read a mesh from a path or ``-`` (stdin, which needs ``file_type``)."""
    if path == "-":
        return mesh_io.read(sys.stdin.buffer.read(), file_type=file_type)
    if not os.path.exists(path):
        raise SpectralcError(f"{path}: no such file")
    if os.path.isdir(path):
        raise SpectralcError(f"{path}: is a directory, not a mesh file")
    try:
        return mesh_io.read(path, file_type=file_type)
    except SpectralcError as exc:
        raise type(exc)(naming(path, exc)) from None


def naming(path: str, exc: BaseException) -> str:
    """The one-line message of ``exc``, prefixed with ``path`` unless it already names it."""
    msg = one_line(exc)
    return msg if msg.startswith(f"{path}:") else f"{path}: {msg}"


def read_bytes(path: str) -> bytes:
    if path == "-":
        return sys.stdin.buffer.read()
    try:
        with open(path, "rb") as fh:
            return fh.read()
    except OSError as exc:
        raise SpectralcError(f"{path}: {exc.strerror or exc}") from None


def check_writable(path: str, force: bool) -> None:
    """Refuse, before any work is done, an output that exists (without ``force``) or cannot be created."""
    if path == "-":
        return
    if os.path.exists(path) and not force:
        raise SpectralcError(f"{path} exists (use --force to overwrite)")
    if os.path.isdir(path):
        raise SpectralcError(f"{path} is a directory")
    directory = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(directory):
        raise SpectralcError(f"{path}: directory {directory} does not exist")
    if not os.access(directory, os.W_OK):
        raise SpectralcError(f"{path}: directory {directory} is not writable")


def write_atomic(path: str, data: bytes, force: bool = False) -> None:
    """Write ``data`` to ``path`` via a temporary file and a rename; ``-`` is stdout.

    An interrupted or failed write leaves no partial file behind.
    """
    if path == "-":
        sys.stdout.buffer.write(data)
        sys.stdout.buffer.flush()
        return
    check_writable(path, force)
    directory = os.path.dirname(os.path.abspath(path))
    try:
        fd, tmp = tempfile.mkstemp(prefix=".spectralc-", suffix=".tmp", dir=directory)
    except OSError as exc:
        raise SpectralcError(f"{path}: cannot write ({exc.strerror or exc})") from None
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        os.replace(tmp, path)
    except BaseException as exc:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        if isinstance(exc, OSError):
            raise SpectralcError(f"{path}: cannot write ({exc.strerror or exc})") from None
        raise


def output_format(path: str, explicit: str | None) -> str:
    fmt = explicit or mesh_io.format_from_name(path)
    if fmt is None:
        raise SpectralcError(
            f"cannot tell the output format of {path!r}; use .obj/.ply/.off/.stl or --output-format"
        )
    return fmt


def emit_json(obj) -> None:
    click.echo(json.dumps(obj, sort_keys=True))


def report_dropped(mesh: mesh_io.Mesh, name: str) -> None:
    if mesh.dropped:
        warn(f"{name}: dropped {', '.join(mesh.dropped)} (the output carries positions and triangles only)")


format_option = click.option(
    "--format", "input_format", type=click.Choice(mesh_io.FORMATS), default=None,
    help="Input mesh format, when it cannot be told from the name (e.g. stdin).",
)
output_format_option = click.option(
    "--output-format", type=click.Choice(mesh_io.FORMATS), default=None,
    help="Output mesh format, when it cannot be told from the name (e.g. -o -).",
)
force_option = click.option("--force", "-f", is_flag=True, help="Overwrite an existing output file.")
json_option = click.option("--json", "as_json", is_flag=True, help="Print the report as one JSON object on stdout.")
quiet_option = click.option("--quiet", "-q", is_flag=True, help="No report line, warnings or progress bar.")


def stderr_is_terminal() -> bool:
    try:
        return sys.stderr.isatty()
    except (AttributeError, ValueError):
        return False


@contextlib.contextmanager
def progress_bar(enabled, total, description):
    """A tqdm bar on stderr, as a callable taking the count done; ``None`` when disabled."""
    if not enabled:
        yield None
        return
    from tqdm import tqdm

    with tqdm(total=total, desc=description, file=sys.stderr, leave=False, unit="patch") as bar:
        def update(done):
            bar.update(done - bar.n)

        update.set_postfix_str = bar.set_postfix_str
        yield update


def map_inputs(func, items, settings, jobs):
    """Yield ``(item[0], func(item, settings) or the SpectralcError it raised)`` per item, in order.

    With ``jobs > 1`` the items run in that many processes, each with one
    eigensolver worker unless ``settings["workers"]`` says otherwise.
    """
    if jobs <= 1 or len(items) <= 1:
        for item in items:
            yield item[0], _call(func, item, settings)
        return
    from concurrent.futures import ProcessPoolExecutor

    settings = dict(settings, progress=False, workers=settings.get("workers") or 1)
    with ProcessPoolExecutor(max_workers=min(jobs, len(items))) as pool:
        futures = [pool.submit(_call, func, item, settings) for item in items]
        for item, future in zip(items, futures):
            yield item[0], future.result()


def _call(func, item, settings):
    try:
        return func(item, settings)
    except SpectralcError as exc:
        return exc
