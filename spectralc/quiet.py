"""Keep third-party C/C++ chatter (pymeshlab, METIS) off stdout.

stdout carries only data (``-o -``) or ``--json``; libraries that print from
native code bypass ``sys.stdout``, so the redirection is done on the file
descriptor.
"""

from __future__ import annotations

import contextlib
import os
import sys


@contextlib.contextmanager
def native_stdout_to_stderr():
    """Redirect file descriptor 1 to file descriptor 2 for the duration of the block."""
    try:
        sys.stdout.flush()
        fd = sys.stdout.fileno()
    except (AttributeError, OSError, ValueError):
        # stdout is not a real file (pytest capture, notebooks): nothing to protect.
        yield
        return
    saved = os.dup(fd)
    try:
        os.dup2(sys.stderr.fileno() if hasattr(sys.stderr, "fileno") else os.open(os.devnull, os.O_WRONLY), fd)
        yield
    finally:
        try:
            sys.stdout.flush()
        except (OSError, ValueError):
            pass
        os.dup2(saved, fd)
        os.close(saved)
