"""The package's layout rules, read from the source (every import, function-level ones included).

* no import cycle between spectralc modules;
* no library module imports more than MAX_IMPORTS other spectralc modules;
* the CLI uses no private (``_name``) name of the library;
* the codec's format tables are explicit and agree with the operator registry.
"""

import ast
from pathlib import Path

import pytest

from spectralc import bitstream, codec, laplacian

PACKAGE = Path(__file__).resolve().parent.parent / "spectralc"
MAX_IMPORTS = 8


def module_name(path):
    parts = ("spectralc",) + path.relative_to(PACKAGE).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def _is_package(name):
    return MODULES[name].name == "__init__.py"


def _resolve(name, node):
    """The spectralc modules an import node refers to, and the names it takes from them."""
    if isinstance(node, ast.Import):
        return [(alias.name, None) for alias in node.names if alias.name.split(".")[0] == "spectralc"]
    if node.level:
        base = name.split(".") if _is_package(name) else name.split(".")[:-1]
        base = base[: len(base) - (node.level - 1)]
        target = ".".join(base + (node.module.split(".") if node.module else []))
    else:
        target = node.module or ""
    if target.split(".")[0] != "spectralc":
        return []
    found = []
    for alias in node.names:
        sub = f"{target}.{alias.name}"
        # ``from . import codec`` names a module; ``from .codec import decode`` a name in one.
        found.append((sub, None) if sub in MODULES else (target, alias.name))
    return found


def imports_of(name):
    """``{module: set of names taken from it}`` for every spectralc import anywhere in ``name``."""
    tree = ast.parse(MODULES[name].read_text(), str(MODULES[name]))
    out = {}
    for node in ast.walk(tree):
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            for target, taken in _resolve(name, node):
                out.setdefault(target, set())
                if taken:
                    out[target].add(taken)
    out.pop(name, None)
    return out


GRAPH = {name: imports_of(name) for name in MODULES}
LIBRARY = [name for name in MODULES if not name.startswith("spectralc.cli") and name != "spectralc"]
CLI = [name for name in MODULES if name.startswith("spectralc.cli")]


def test_the_parser_sees_function_level_imports():
    # rate_control imports the metric inside a function; it must be an edge.
    assert "spectralc.metrics" in GRAPH["spectralc.rate_control"]
    assert "spectralc.codec" in GRAPH["spectralc.cli.encode_cmd"]


def _cycle():
    """One import cycle as a list of modules, or None (depth-first search)."""
    state, stack = {}, []

    def visit(node):
        state[node] = "open"
        stack.append(node)
        for nxt in GRAPH.get(node, {}):
            if nxt not in MODULES:
                continue
            if state.get(nxt) == "open":
                return stack[stack.index(nxt):] + [nxt]
            if nxt not in state:
                found = visit(nxt)
                if found:
                    return found
        state[node] = "done"
        stack.pop()
        return None

    for start in MODULES:
        if start not in state:
            found = visit(start)
            if found:
                return found
    return None


def test_no_import_cycle():
    cycle = _cycle()
    assert cycle is None, " -> ".join(cycle)


@pytest.mark.parametrize("name", LIBRARY)
def test_no_library_module_imports_more_than_eight_others(name):
    others = sorted(m for m in GRAPH[name] if m in MODULES and m != "spectralc")
    assert len(others) <= MAX_IMPORTS, f"{name} imports {len(others)}: {', '.join(others)}"


@pytest.mark.parametrize("name", CLI)
def test_the_cli_uses_no_private_library_name(name):
    tree = ast.parse(MODULES[name].read_text())
    library = {m for m in GRAPH[name] if not m.startswith("spectralc.cli")}
    private = [f"{m}.{t}" for m in library for t in GRAPH[name][m] if t.startswith("_") and not t.startswith("__")]
    private += [m for m in library if m.rsplit(".", 1)[-1].startswith("_")]
    # ``codec._x``: attributes of names bound to library modules.
    bound = {}
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            for target, taken in _resolve(name, node):
                if taken is None and target in library:
                    alias = next(a for a in node.names if target.endswith("." + a.name))
                    bound[alias.asname or alias.name] = target
    for node in ast.walk(tree):
        if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id in bound
                and node.attr.startswith("_") and not node.attr.startswith("__")):
            private.append(f"{bound[node.value.id]}.{node.attr}")
    assert not private, f"{name} uses {', '.join(sorted(private))}"


def test_codec_operator_codes_are_explicit_and_registered():
    assert bitstream.LAPLACIAN_CODES == {"kirchhoff": 0, "tutte": 1}
    for name in bitstream.LAPLACIAN_CODES:
        assert not laplacian.OPERATORS[name].needs_geometry  # a decoder rebuilds it from connectivity
    assert set(codec.LAPLACIANS) == set(bitstream.LAPLACIAN_CODES)
