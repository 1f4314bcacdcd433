"""The ``spectralc`` command line: a thin click layer over the Python API.

One module per subcommand; each only parses options, calls the API and reports.
"""

from __future__ import annotations

import click

from .. import __version__

EPILOG = """\b
Exit codes: 0 success, 1 some of several inputs failed, 2 usage or input error.
Messages go to stderr; stdout carries only data (-o -) or --json.
"""


@click.group(epilog=EPILOG, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="spectralc")
def main():
    """Spectral compression, filtering and smoothing of triangle meshes."""


def _register():
    from . import compare_cmd, decode_cmd, encode_cmd, filter_cmd, info_cmd, smooth_cmd

    for module in (encode_cmd, decode_cmd, info_cmd, compare_cmd, smooth_cmd, filter_cmd):
        main.add_command(module.command)


_register()
