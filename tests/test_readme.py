"""Every example in the README runs: each fenced ``sh`` and ``python`` block, as a reader would run it.

The conventions, also stated in the README under its first commands:

- Each block runs in its own fresh temporary directory holding a copy of ``sample_meshes/``, so the
  examples name the bundled meshes (``sample_meshes/spot.obj``) and the files earlier lines of the
  same block wrote.
- A ``sh`` block runs line by line in bash with ``pipefail``; ``spectralc`` and ``python`` are this
  checkout's CLI and interpreter. Every line must exit with 0.
- ``pip install ...`` steps of a ``&&`` chain are left out: the suite already runs in the installed
  checkout.
- A line whose comment says ``not run by tests/test_readme.py`` is skipped (the comment says why:
  it is the suite itself, it needs a cluster, ...).
- A ``python`` block runs as a script with this checkout first on ``sys.path``.

New README examples are picked up without touching this file.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
SKIP_MARK = "not run by tests/test_readme.py"
LANGUAGES = ("sh", "python")
TIMEOUT_SECONDS = 300
# An ``sh`` line's ``spectralc`` and ``python`` are the checkout's, whatever is on PATH.
SHELL_PRELUDE = ("set -o pipefail\n"
                 'spectralc() { "$SPECTRALC_PYTHON" -m spectralc "$@"; }\n'
                 'python() { "$SPECTRALC_PYTHON" "$@"; }\n')

_FENCE = re.compile(r"^```([A-Za-z0-9_+-]*)[^\n]*\n(.*?)^```[ \t]*$", re.MULTILINE | re.DOTALL)
_PIP_STEP = re.compile(r"^\s*pip3? install\b")


def code_blocks(text):
    """``(language, first line number, code)`` of every fenced ``sh`` or ``python`` block of a Markdown text."""
    blocks = []
    for match in _FENCE.finditer(text):
        language = match.group(1).lower()
        if language in LANGUAGES:
            first_line = text.count("\n", 0, match.start(2)) + 1
            blocks.append((language, first_line, match.group(2)))
    return blocks


def shell_commands(code, first_line):
    """``(line number, command)`` of each runnable line of an ``sh`` block, after the conventions above."""
    commands = []
    for offset, line in enumerate(code.splitlines()):
        if not line.strip() or line.lstrip().startswith("#") or SKIP_MARK in line:
            continue
        steps = [step for step in line.split("&&") if not _PIP_STEP.match(step)]
        if steps:
            commands.append((first_line + offset, "&&".join(steps).strip()))
    return commands


def environment():
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT)] + [p for p in [env.get("PYTHONPATH")] if p])
    env["SPECTRALC_PYTHON"] = sys.executable
    # Dense eigensolves run several times faster on one BLAS thread on a shared machine.
    env.setdefault("OPENBLAS_NUM_THREADS", "1")
    return env


def workspace(tmp_path):
    shutil.copytree(ROOT / "sample_meshes", tmp_path / "sample_meshes")
    return tmp_path


def run_shell(command, cwd):
    return subprocess.run(["bash", "-c", SHELL_PRELUDE + command], cwd=cwd, env=environment(),
                          capture_output=True, text=True, timeout=TIMEOUT_SECONDS)


def run_python(code, cwd):
    script = Path(cwd) / "readme_example.py"
    script.write_text(code)
    return subprocess.run([sys.executable, str(script)], cwd=cwd, env=environment(),
                          capture_output=True, text=True, timeout=TIMEOUT_SECONDS)


def failure(where, command, result):
    return f"README.md:{where}: `{command}` exited with {result.returncode}\n{result.stderr[-3000:]}"


def run_block(language, first_line, code, cwd):
    """Run one block; return None, or the message of its first failing line."""
    if language == "python":
        result = run_python(code, cwd)
        return None if result.returncode == 0 else failure(first_line, "python block", result)
    for line, command in shell_commands(code, first_line):
        result = run_shell(command, cwd)
        if result.returncode != 0:
            return failure(line, command, result)
    return None


BLOCKS = code_blocks(README.read_text(encoding="utf-8"))


def test_the_readme_has_the_examples_this_file_runs():
    assert sum(language == "sh" for language, _, _ in BLOCKS) >= 2
    assert sum(language == "python" for language, _, _ in BLOCKS) >= 1
    assert sum(len(shell_commands(code, line)) for language, line, code in BLOCKS if language == "sh") >= 10


@pytest.mark.parametrize("language, first_line, code", BLOCKS,
                         ids=[f"{language}-block-at-line-{line}" for language, line, _ in BLOCKS])
def test_readme_example_runs(tmp_path, language, first_line, code):
    message = run_block(language, first_line, code, workspace(tmp_path))
    assert message is None, message


# --- the harness itself: it must fail when an example breaks ---------------------------

BROKEN = f"""
Some text.

```sh
pip install -e . && spectralc info sample_meshes/suzanne.obj.spc
echo this line is fine
python -m pytest   # {SKIP_MARK}: it is the suite
```

```python
import spectralc
spectralc.read("sample_meshes/no-such-mesh.obj")
```

```text
not code
```
"""


def test_harness_reports_the_failing_line_and_skips_what_it_is_told(tmp_path):
    blocks = code_blocks(BROKEN)
    assert [(language, line) for language, line, _ in blocks] == [("sh", 5), ("python", 11)]
    language, line, code = blocks[0]
    assert shell_commands(code, line) == [(5, "spectralc info sample_meshes/suzanne.obj.spc"),
                                          (6, "echo this line is fine")]
    message = run_block(language, line, code, workspace(tmp_path))
    assert message.startswith("README.md:5: `spectralc info sample_meshes/suzanne.obj.spc` exited with 2")
    assert "suzanne.obj.spc" in message.splitlines()[1]
    message = run_block(*blocks[1], tmp_path)
    assert message.startswith("README.md:11: `python block` exited with 1") and "no-such-mesh.obj" in message


def test_harness_runs_pipelines_with_pipefail(tmp_path):
    result = run_shell("spectralc info missing.spc | cat", workspace(tmp_path))
    assert result.returncode == 2
