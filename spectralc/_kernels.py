"""How the numba kernels load: in Python for small inputs, compiled by numba otherwise.

A fresh process pays about 0.6 s to import numba and load its first cached
kernel (numba's one-time target set-up), more than all of a 1,000-vertex
mesh's kernels take in plain Python (bench/RESULTS.md, issue 13). So every
kernel is written once, as a Python function under :func:`kernel`, and a
call runs it

* in Python, without importing numba, while the process's Python kernel calls
  have taken less than :data:`PYTHON_SECONDS` of CPU in all and the call's
  input has at most :data:`PYTHON_ROWS` rows (a kernel may have a vectorised
  numpy version for this, :meth:`Kernel.vectorised`);
* else compiled: the first such call imports numba and turns every kernel of
  the process into a numba dispatcher (:func:`load`), loaded from numba's
  on-disk cache; the process stays compiled from then on.

Both run the same code on the same integers and floats, so they give the
same results bit for bit: a kernel's arithmetic must not depend on the
width numba gives its integers (widen numpy scalars of small types with
``int()`` before arithmetic that may leave their range). ``tests/test_kernels.py``
compares both on several meshes.

Kernels that call each other refer to one another through their module's
globals: :class:`Kernel` objects until :func:`load`, numba dispatchers after,
which is what numba compiles against. In Python a kernel runs as a copy of
its function whose globals name its callees' plain functions, so an inner
call costs a Python call and no dispatch (a quarter of a small mesh's kernel
time otherwise).
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import importlib.util
import os
import sys
import types
import time

#: CPU seconds of Python kernel calls a process runs before it loads numba:
#: about what importing numba and loading the cached kernels costs (0.6 s of
#: CPU on the 2-core machine), so a run of small files pays at most about
#: twice the better of both.
PYTHON_SECONDS = 0.5
#: A call whose input (its ``size`` argument: a length or a count) exceeds this runs compiled.
PYTHON_ROWS = 20000
#: Set (to anything but "" or "0") to load numba for every kernel call, as before this module.
ALWAYS_COMPILED_ENV = "SPECTRALC_COMPILED_KERNELS"

_KERNELS = []  # every Kernel made so far
_state = {"compiled": False, "python_seconds": 0.0, "stale": set()}
_PLAIN_GLOBALS = {}  # module name -> its globals with every Kernel replaced by its plain function
_GUARDS = []  # (package, module names, stamp file name): kernel caches checked against a source stamp
_WARM_UPS = {}  # guard -> the function that compiles its kernels
#: What wraps the compile of a stale guarded cache: a context manager factory (``connectivity.while_compiling``).
COMPILING = [contextlib.nullcontext]


class Kernel:
    """A kernel that runs in Python or compiled (see the module docstring).

    Attributes
    ----------
    py_func : function
        The Python function.
    options : dict
        ``numba.njit``'s options.
    size : int or None
        Index of the argument whose length (or value, for an int) measures the
        call's input; None: never run in Python (too slow there).
    dispatcher : numba dispatcher or None
        After :func:`load`.
    """

    def __init__(self, func, options, size):
        self.py_func, self.options, self.size = func, options, size
        self.dispatcher = None
        self._plain = None  # py_func calling its callees' plain Python functions (:func:`_plain_function`)
        functools.update_wrapper(self, func)

    def vectorised(self, func):
        """Decorator: ``func`` runs instead of the loops in Python (numpy, the same results; a test compares them)."""
        self._plain = func
        return func

    def __call__(self, *args):
        if _state["compiled"]:
            return self.dispatcher(*args)
        if not self._runs_in_python(args):
            load()
            return self.dispatcher(*args)
        start = time.process_time()
        try:
            return _plain_function(self)(*args)
        finally:
            _state["python_seconds"] += time.process_time() - start

    def _runs_in_python(self, args):
        if self.size is None or _state["python_seconds"] >= PYTHON_SECONDS:
            return False
        if os.environ.get(ALWAYS_COMPILED_ENV, "") not in ("", "0"):
            return False
        n = args[self.size] if self.size < len(args) else 0
        return (len(n) if hasattr(n, "__len__") else int(n)) <= PYTHON_ROWS


def _plain_function(made):
    """``made.py_func`` with globals in which every kernel is a plain function (made once)."""
    if made._plain is None:
        func = made.py_func
        made._plain = types.FunctionType(func.__code__, _plain_globals(func.__module__), func.__name__,
                                         func.__defaults__, func.__closure__)
    return made._plain


def _plain_globals(module):
    if module not in _PLAIN_GLOBALS:
        namespace = _PLAIN_GLOBALS[module] = dict(vars(sys.modules[module]))
        for name, value in list(namespace.items()):
            if isinstance(value, Kernel):
                namespace[name] = _plain_function(value)
    return _PLAIN_GLOBALS[module]


def kernel(size=0, **options):
    """Decorator: a kernel for ``numba.njit(**options)``, run in Python while small (:class:`Kernel`).

    Parameters
    ----------
    size : int or None
        Index of the argument that measures a call's input, or None to always compile.
    **options
        For ``numba.njit`` (``cache=True``, ``inline="always"``, ...).
    """

    def decorate(func):
        made = Kernel(func, options, size)
        _KERNELS.append(made)
        if _state["compiled"]:
            _compile(made)
            _rebind(sys.modules[func.__module__])
        return made

    return decorate


def compiled() -> bool:
    """Whether this process's kernels run compiled (numba is loaded)."""
    return _state["compiled"]


def load(write_stamp=True) -> None:
    """Import numba and make every kernel, now and later, a numba dispatcher (once per process).

    Parameters
    ----------
    write_stamp : bool
        When a guarded cache (:func:`guard_cache`) is stale, delete it and
        stamp it current at once (every kernel cached from then on comes from
        the current sources); False leaves it stale until :func:`write_stamp_of`,
        so that :func:`stamp_current` can tell.
    """
    if _state["compiled"]:
        return
    for made in _KERNELS:
        _compile(made)
    for module in {made.py_func.__module__ for made in _KERNELS}:
        _rebind(sys.modules[module])
    _state["compiled"] = True
    for guard in _GUARDS:
        _check_stamp(*guard)
        if write_stamp and guard in _state["stale"]:
            if guard in _WARM_UPS:  # compile them now, at one place the caller can wrap
                with COMPILING[0]():
                    _WARM_UPS[guard]()
            write_stamp_of(*guard)


def _compile(made):
    import numba

    made.dispatcher = numba.njit(**made.options)(made.py_func)


def _rebind(module):
    # numba resolves a kernel's callees from its module's globals at compile time.
    for name, value in list(vars(module).items()):
        if isinstance(value, Kernel) and value.dispatcher is not None:
            setattr(module, name, value.dispatcher)


# --------------------------------------------------------------------------
# the compiled kernels' on-disk cache


def guard_cache(package, modules, stamp, warm_up=None):
    """Check the cached code of ``modules`` against a stamp of their sources whenever numba loads.

    numba keys a cached kernel on its own source file only, so a kernel that
    inlines one from another module would keep running the old code after
    that module changed. On :func:`load`, when the stamp file ``stamp`` (in
    numba's cache folder) does not hold the fingerprint of every module's
    source (and numba's and Python's versions), every cached kernel of these
    modules is deleted (see :func:`load` for when the stamp is rewritten);
    ``warm_up``, if given, then compiles them at once, inside :data:`COMPILING`.
    """
    guard = (package, tuple(modules), stamp)
    _GUARDS.append(guard)
    if warm_up is not None:
        _WARM_UPS[guard] = warm_up
    if _state["compiled"]:
        _check_stamp(*guard)


def cache_folder(package, module):
    """numba's cache folder for the kernels of ``package.module`` (None: numba caches nowhere)."""
    load(write_stamp=False)
    found = importlib.util.find_spec(f"{package}.{module}").origin
    for made in _KERNELS:
        if made.dispatcher is not None and made.options.get("cache") and \
                sys.modules[made.py_func.__module__].__file__ == found:
            cache = getattr(made.dispatcher, "_cache", None)
            return getattr(cache, "_cache_path", None)
    return None


def stamp_current(package, modules, stamp) -> bool:
    """Whether the cache of ``modules`` was found current when numba loaded (see :func:`guard_cache`)."""
    load(write_stamp=False)
    return (package, tuple(modules), stamp) not in _state["stale"]


def write_stamp_of(package, modules, stamp) -> None:
    """Record the cache of ``modules`` as current (after compiling them)."""
    folder = cache_folder(package, modules[0])
    if folder is None:
        return
    import tempfile

    try:
        fd, tmp = tempfile.mkstemp(dir=folder, prefix=".stamp-")
        with os.fdopen(fd, "w") as fh:
            fh.write(_fingerprint(package, modules))
        os.replace(tmp, os.path.join(folder, stamp))
    except OSError:
        pass  # a read-only cache: it stays stale, which only repeats the compile note
    _state["stale"].discard((package, tuple(modules), stamp))


def _check_stamp(package, modules, stamp):
    folder = cache_folder(package, modules[0])
    if folder is None:
        return  # nowhere to cache: numba compiles in memory, nothing stale can run
    try:
        with open(os.path.join(folder, stamp)) as fh:
            if fh.read() == _fingerprint(package, modules):
                return
    except OSError:
        pass
    for name in os.listdir(folder) if os.path.isdir(folder) else ():
        if name.startswith(tuple(m + "." for m in modules)) and name.endswith((".nbi", ".nbc")):
            try:
                os.unlink(os.path.join(folder, name))
            except OSError:
                pass
    _state["stale"].add((package, tuple(modules), stamp))


def _fingerprint(package, modules) -> str:
    import numba

    digest = hashlib.sha256(f"{sys.version}|numba {numba.__version__}".encode())
    for module in modules:
        with open(importlib.util.find_spec(f"{package}.{module}").origin, "rb") as fh:
            digest.update(fh.read())
    return digest.hexdigest()
