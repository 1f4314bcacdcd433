"""Does a branch change what the encoder writes? Default files and fixed-step files of the shared meshes, per checkout.

Each checkout (``--code``, first on ``PYTHONPATH`` of its own child process)
encodes every shared mesh at default settings (rate control) and at the
fixed ``--steps``; the table has the bytes per checkout, the size change
against the first checkout, whether the files are byte-identical, and the
measured RMS of the default file (rate control's verification). Equal bytes
mean an RD cost of exactly 0; otherwise the change is at the error shown.

Usage::

    python bench/check_rd.py --code /work/main . --steps 1e-3 4e-3
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

MESH_DIR = Path(__file__).resolve().parents[2] / "shared" / "meshes"

CHILD = r"""
import hashlib, json, sys
import spectralc
from spectralc import codec
mesh = spectralc.read(sys.argv[1])
out = {}
result = codec.encode(mesh.vertices, mesh.faces)
out["default"] = [len(result.blob), hashlib.sha256(result.blob).hexdigest()[:12], result.rate_control.error["rms"]]
for step in sys.argv[2:]:
    blob = codec.encode(mesh.vertices, mesh.faces, codec.Settings(step=float(step))).blob
    out[step] = [len(blob), hashlib.sha256(blob).hexdigest()[:12], None]
print(json.dumps(out))
"""


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--code", nargs="+", default=["/work/main", "."])
    ap.add_argument("--meshes", nargs="*", default=None, help="stems in ../shared/meshes (default: all)")
    ap.add_argument("--steps", nargs="*", default=["1e-3", "4e-3"])
    args = ap.parse_args()
    names = args.meshes or [p.stem for p in sorted(MESH_DIR.glob("*.*")) if p.suffix in (".obj", ".ply", ".off", ".stl")]
    print(f"Command: `python bench/check_rd.py {' '.join(sys.argv[1:])}`\n")
    print("| mesh | setting | " + " | ".join(f"bytes ({c})" for c in args.code) + " | change | identical | rms (default) |")
    print("|---|---|" + "---|" * len(args.code) + "---|---|---|")
    for name in names:
        src = next(MESH_DIR.glob(name + ".*"))
        results = []
        for code in args.code:
            env = dict(os.environ, PYTHONPATH=str(Path(code).resolve()) + os.pathsep + os.environ.get("PYTHONPATH", ""))
            # Not from a checkout's folder: ``-c`` puts the working directory ahead of PYTHONPATH.
            res = subprocess.run([sys.executable, "-c", CHILD, str(src), *args.steps], env=env,
                                 capture_output=True, text=True, check=True, cwd=tempfile.gettempdir())
            results.append(json.loads(res.stdout))
        for setting in ["default", *args.steps]:
            rows = [r[setting] for r in results]
            change = rows[-1][0] / rows[0][0] - 1
            same = len({r[1] for r in rows}) == 1
            rms = " / ".join(f"{r[2]:.3g}" for r in rows) if rows[0][2] is not None else "–"
            print(f"| {name} | {setting} | " + " | ".join(str(r[0]) for r in rows)
                  + f" | {change:+.2%} | {'yes' if same else 'no'} | {rms} |", flush=True)


if __name__ == "__main__":
    main()
