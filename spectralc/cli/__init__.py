"""The ``spectralc`` command line: a thin click layer over the Python API.

One module per subcommand; each only parses options, calls the API and
reports. A subcommand's module is imported only when that subcommand runs
(or shows its help), and the modules import the library inside their
command functions, so ``spectralc --help`` and argument errors cost no more
than click itself.
"""

from __future__ import annotations

import gc
import importlib
import os
import sys

import click

from .. import __version__
from .common import DEBUG_ENV

EPILOG = f"""\b
Exit codes: 0 success, 1 some of several inputs failed, 2 usage or input
error, 3 internal error (a bug in spectralc: please report it), 130 interrupted.
Messages go to stderr; stdout carries only data (-o -) or --json.
--debug (or {DEBUG_ENV}=1) shows the traceback of an error.
"""

#: Subcommand name -> (module in this package, one-line help shown by ``spectralc --help``).
COMMANDS = {
    "encode": ("encode_cmd", "Compress triangle meshes into .spc files."),
    "decode": ("decode_cmd", "Decompress .spc files into meshes."),
    "info": ("info_cmd", "Show a .spc file's header, parameters and section sizes."),
    "compare": ("compare_cmd", "Surface error between two meshes."),
    "smooth": ("smooth_cmd", "Smooth a mesh (Laplacian, Taubin or implicit)."),
    "filter": ("filter_cmd", "Filter a mesh's spectrum (lowpass, heat, band...)."),
}


#: Subcommands whose every BLAS call runs on one thread (info makes none; the codec and decoder run under
#: :func:`spectralc.transform.one_blas_thread`, patch solves too): their processes start OpenBLAS
#: without its thread pool, which cost 0.03-0.06 s of CPU at start-up (numpy's and scipy's each start
#: one; bench/RESULTS.md, issue 13). Same results: the limit was one thread already.
SINGLE_THREADED_BLAS = ("encode", "decode", "info")
#: The thread count OpenBLAS reads when numpy or scipy first loads it (a value the user set is kept).
BLAS_THREADS_ENV = "OPENBLAS_NUM_THREADS"


def own_process() -> bool:
    """Whether this process runs the command line alone: numpy is not loaded yet when a subcommand is chosen.

    A Python caller (the tests, ``CliRunner``) has loaded it, and the process-wide
    settings below (:func:`start_blas_single_threaded`, the frozen garbage
    collector) are left alone for it.
    """
    return "numpy" not in sys.modules


def start_blas_single_threaded():
    """Have OpenBLAS start with one thread, unless the user chose a count or this is not :func:`own_process`.

    With numpy loaded its OpenBLAS has started already, and the environment,
    which worker processes inherit, is left alone.
    """
    if own_process():
        os.environ.setdefault(BLAS_THREADS_ENV, "1")


class LazyGroup(click.Group):
    """A group that imports a subcommand's module only when the subcommand is used."""

    def list_commands(self, ctx):
        return list(COMMANDS)

    def get_command(self, ctx, name):
        if name not in COMMANDS:
            return None
        own = own_process()
        if name in SINGLE_THREADED_BLAS:
            start_blas_single_threaded()
        module = importlib.import_module(f"{__name__}.{COMMANDS[name][0]}")
        if own:
            # The import graph's objects live as long as the process: in the collector's permanent
            # generation, later full collections do not sweep them again (one was 0.015 s of a
            # 1,002-vertex encode; bench/RESULTS.md, issue 13).
            gc.freeze()
        return module.command

    def format_commands(self, ctx, formatter):
        # The one-line helps come from the table, so listing them imports nothing.
        with formatter.section("Commands"):
            formatter.write_dl([(name, short) for name, (_, short) in COMMANDS.items()])


@click.group(cls=LazyGroup, epilog=EPILOG, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="spectralc")
@click.option("--debug", is_flag=True, help=f"Show tracebacks of errors (same as {DEBUG_ENV}=1).")
def main(debug):
    """Spectral compression, filtering and smoothing of triangle meshes."""
    if debug:
        # The environment, not a global, so that worker processes see it too.
        os.environ[DEBUG_ENV] = "1"
