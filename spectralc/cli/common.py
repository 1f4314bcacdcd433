"""Shared plumbing of the subcommands: input reading, atomic output, error reporting.

Exit codes (documented in ``spectralc --help`` and the README):
0 success, 1 some of several inputs failed, 2 usage or input error.
"""

from __future__ import annotations

import functools
import json
import os
import sys
import tempfile
import time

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
        if not file_type:
            raise SpectralcError("reading a mesh from stdin needs --format (obj, ply, off or stl)")
        return mesh_io.read(sys.stdin.buffer.read(), file_type=file_type)
    if not os.path.exists(path):
        raise SpectralcError(f"{path}: no such file")
    return mesh_io.read(path, file_type=file_type)


def read_bytes(path: str) -> bytes:
    if path == "-":
        return sys.stdin.buffer.read()
    try:
        with open(path, "rb") as fh:
            return fh.read()
    except OSError as exc:
        raise SpectralcError(f"{path}: {exc.strerror or exc}") from None


def check_writable(path: str, force: bool) -> None:
    """Refuse to clobber an existing file before any work is done."""
    if path != "-" and os.path.exists(path) and not force:
        raise SpectralcError(f"{path} exists (use --force to overwrite)")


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
    fd, tmp = tempfile.mkstemp(prefix=".spectralc-", suffix=".tmp", dir=directory)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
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


class Timer:
    """Collects wall-clock time per named stage, for ``--verbose``."""

    def __init__(self):
        self.stages = {}
        self._t0 = time.perf_counter()

    def total(self) -> float:
        return time.perf_counter() - self._t0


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
