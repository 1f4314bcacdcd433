"""Contours at scale: a 1,000,000-point closed contour through encode and decode.

Measures, medians of ``--repeats`` runs in one process (and the same for the
peer, DracoPy's point-cloud coder on the same points, in the same run):

* the library path: ``curve_codec.analyse`` + default rate control
  (``curve_rate_control.encode_for_error`` at the default bound), then
  ``curve_codec.decode``;
* the command line: ``spectralc encode big.obj -o big.spc`` and
  ``spectralc decode big.spc -o big.obj`` as subprocesses (these add the
  OBJ text reading and writing of a million points).

Usage: ``python bench/bench_curves.py [--points 1000000] [--repeats 3] [--noise 1e-5] [--name curves]``;
writes ``bench/results/NAME.md`` (``--name``, default ``curves``).
"""

import argparse
import os
import platform
import subprocess
import sys
import tempfile

from timing import median_time  # bench/timing.py, beside this script

import numpy as np

from spectralc import codec, curve_codec, curve_io, curve_metrics, curve_rate_control


def contour(n, noise=1e-5):
    """A closed 3D contour with detail at several scales plus Gaussian noise of ``noise`` (absolute; diagonal ≈ 3.3)."""
    t = 2 * np.pi * np.arange(n) / n
    r = 1 + 0.3 * np.cos(5 * t) + 0.05 * np.sin(37 * t) + 0.01 * np.cos(301 * t)
    P = np.c_[r * np.cos(t), r * np.sin(t), 0.1 * np.sin(3 * t)]
    return curve_io.Curve(P + np.random.default_rng(0).normal(scale=noise, size=P.shape), closed=True)


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--points", type=int, default=1_000_000)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--noise", type=float, default=1e-5,
                        help="absolute noise; 1e-5 leaves the contour nearly band-limited at the default bound, "
                             "1e-3 (3e-4 of the diagonal) makes most coefficients survive")
    parser.add_argument("--name", default="curves")
    args = parser.parse_args()
    c = contour(args.points, args.noise)
    lines = [f"# Contours: {args.points:,} points, noise {args.noise:g}", "",
             f"Command: `python bench/bench_curves.py --points {args.points} --repeats {args.repeats} "
             f"--noise {args.noise:g} --name {args.name}`; "
             f"machine {platform.machine()} with {os.cpu_count()} cores, shared (load average "
             f"{os.getloadavg()[0]:.1f} at the start); medians of {args.repeats} runs.", ""]

    enc_s, result = median_time(lambda: curve_rate_control.encode_for_error(curve_codec.analyse([c]),
                                                                      codec.DEFAULT_MAX_ERROR), args.repeats)
    dec_s, decoded = median_time(lambda: curve_codec.decode(result.blob), args.repeats)
    err = curve_metrics.polyline_error([c], decoded)
    rms_pt = float(np.sqrt(np.mean(np.sum((decoded[0].points - c.points) ** 2, axis=1)))) / err["diag"]

    import DracoPy

    P = c.points.astype(np.float32)
    draco_enc_s, draco_blob = median_time(lambda: DracoPy.encode(P, quantization_bits=14, compression_level=7),
                                    args.repeats)
    draco_dec_s, draco_pc = median_time(lambda: DracoPy.decode(draco_blob), args.repeats)
    draco_pts = np.asarray(draco_pc.points, dtype=np.float64)

    with tempfile.TemporaryDirectory() as d:
        src, spc, out = (os.path.join(d, name) for name in ("big.obj", "big.spc", "decoded.obj"))
        curve_io.write_curves(src, [c])
        env = dict(os.environ, PYTHONPATH=os.pathsep.join([os.getcwd(), os.environ.get("PYTHONPATH", "")]))
        cli = [sys.executable, "-m", "spectralc"]
        cli_enc_s, _ = median_time(lambda: subprocess.run(cli + ["encode", src, "-o", spc, "--force", "-q"],
                                                    check=True, env=env), args.repeats)
        cli_dec_s, _ = median_time(lambda: subprocess.run(cli + ["decode", spc, "-o", out, "--force", "-q"],
                                                    check=True, env=env), args.repeats)
        obj_mb = os.path.getsize(src) / 1e6

    lines += [
        "| path | encode s | decode s | together s | bytes | error |",
        "|---|---|---|---|---|---|",
        f"| spectralc library (default rate control, bound {codec.DEFAULT_MAX_ERROR:g}) | {enc_s:.2f} | "
        f"{dec_s:.2f} | **{enc_s + dec_s:.2f}** | {len(result.blob):,} | polyline rms {err['rms']:.3g}, "
        f"per-point rms {rms_pt:.3g} |",
        f"| spectralc CLI, OBJ in and out ({obj_mb:.0f} MB OBJ) | {cli_enc_s:.2f} | {cli_dec_s:.2f} | "
        f"**{cli_enc_s + cli_dec_s:.2f}** | | |",
        f"| peer: DracoPy point cloud, 14 bits, level 7 (no order kept) | {draco_enc_s:.2f} | {draco_dec_s:.2f} | "
        f"{draco_enc_s + draco_dec_s:.2f} | {len(draco_blob):,} | {len(draco_pts):,} points back |",
        "",
        f"Ratio spectralc library / Draco (encode + decode): {(enc_s + dec_s) / (draco_enc_s + draco_dec_s):.2f}.",
    ]
    text = "\n".join(lines) + "\n"
    os.makedirs("bench/results", exist_ok=True)
    with open(f"bench/results/{args.name}.md", "w") as fh:
        fh.write(text)
    print(text)


if __name__ == "__main__":
    main()
