"""Contours (chapter §1–3) through the library and the command line.

The seed's identities are checked against numpy computed independently of
spectralc: dense eigendecompositions of the 1D Laplacians, a numpy FFT
lowpass, eq. 9's eigenvalues, and smoothing's limit, the centroid.
"""

import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from spectralc import container, curve_codec, curve_filtering, curve_io, curve_metrics, curve_transform
from spectralc.cli import main
from spectralc.curve_io import Curve
from spectralc.curve_rate_control import encode
from spectralc.errors import ContainerError, MeshError

SAMPLES = Path(__file__).resolve().parent.parent / "sample_meshes"
HEART = SAMPLES / "contours" / "heart.obj"


def run(*args):
    return CliRunner().invoke(main, [str(a) for a in args], catch_exceptions=False)


def ok(*args):
    result = run(*args)
    assert result.exit_code == 0, result.output
    return result


def one_line_error(result):
    assert result.exit_code == 2, result.output
    lines = [l for l in result.stderr.splitlines() if l.strip()]
    assert len(lines) == 1 and lines[0].startswith("spectralc: error:"), result.stderr
    return lines[0]


def wobbly(n=300, closed=True, seed=0):
    """A noisy 3D closed or open curve (not band-limited)."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 2 * np.pi, n, endpoint=not closed) if not closed else 2 * np.pi * np.arange(n) / n
    P = np.c_[np.cos(t) * (1 + 0.2 * np.cos(5 * t)), np.sin(t), 0.3 * np.sin(2 * t)]
    return Curve(P + rng.normal(scale=0.01, size=P.shape), closed)


def diagonal(P):
    return float(np.linalg.norm(P.max(axis=0) - P.min(axis=0)))


# --------------------------------------------------------------------------- the bases


@pytest.mark.parametrize("n", [3, 4, 9, 64, 101])
def test_real_dft_is_the_eigenbasis_of_the_circulant_laplacian(n):
    L = np.eye(n) - 0.5 * (np.roll(np.eye(n), 1, axis=1) + np.roll(np.eye(n), -1, axis=1))  # eq. 3
    E = curve_transform.synthesise(np.eye(n), closed=True)  # its columns are the basis
    k = np.arange(1, n + 1)
    lam9 = 2 * np.sin(np.pi * (k // 2) / n) ** 2  # eq. 9
    np.testing.assert_allclose(E.T @ E, np.eye(n), atol=1e-12)
    np.testing.assert_allclose(L @ E, E * lam9, atol=1e-12)
    np.testing.assert_allclose(np.linalg.eigvalsh(L), np.sort(lam9), atol=1e-12)
    np.testing.assert_allclose(curve_transform.eigenvalues(n, True), lam9, atol=1e-15)


@pytest.mark.parametrize("n", [2, 5, 64, 100])
def test_dct_is_the_eigenbasis_of_j110(n):
    alpha = 0.5
    J = np.eye(n) - alpha * (np.eye(n, k=1) + np.eye(n, k=-1))
    J[0, 0] = J[-1, -1] = 1 - alpha  # J(1, 1, 0)
    E = curve_transform.synthesise(np.eye(n), closed=False)
    lam = curve_transform.eigenvalues(n, False)
    np.testing.assert_allclose(E.T @ E, np.eye(n), atol=1e-12)
    np.testing.assert_allclose(J @ E, E * lam, atol=1e-12)
    np.testing.assert_allclose(np.linalg.eigvalsh(J), lam, atol=1e-12)
    np.testing.assert_allclose(curve_transform.laplacian(n, False).toarray(), J)


def test_a_million_points_in_one_transform():
    X = np.random.default_rng(1).normal(size=(1_000_000, 2))
    for closed in (True, False):
        C = curve_transform.analyse(X, closed)
        assert np.isclose(np.sum(C**2), np.sum(X**2))  # Parseval
        assert np.allclose(curve_transform.synthesise(C, closed), X, atol=1e-9)


# --------------------------------------------------------------------------- files


def test_obj_polylines_round_trip_closed_and_open(tmp_path):
    a, b = wobbly(50, True), wobbly(20, False, seed=2)
    path = tmp_path / "two.obj"
    curve_io.write_curves(path, [a, b])
    text = path.read_text().splitlines()
    assert text.count("l " + " ".join(map(str, range(1, 51))) + " 1") == 1
    assert "l " + " ".join(map(str, range(51, 71))) in text
    back = curve_io.read_curves(path)
    assert [(len(c), c.closed) for c in back] == [(50, True), (20, False)]
    assert np.array_equal(back[0].points, a.points) and np.array_equal(back[1].points, b.points)


def test_obj_negative_and_slash_indices(tmp_path):
    path = tmp_path / "rel.obj"
    path.write_text("v 0 0 0\nv 1 0 0\nv 1 1 0\nl -3/1 -2/2 -1/3 -3/1\n")
    (c,) = curve_io.read_curves(path)
    assert c.closed and len(c) == 3


def test_text_curves_2d_closed_unless_open(tmp_path):
    path = tmp_path / "pts.xy"
    path.write_text("# two outlines\n0 0\n1 0\n1 1\n\n5 5\n6 5\n6 6\n7 7\n")
    curves = curve_io.read_curves(path)
    assert [(len(c), c.closed) for c in curves] == [(3, True), (4, True)]
    assert all(np.all(c.points[:, 2] == 0) for c in curves)
    assert not any(c.closed for c in curve_io.read_curves(path, closed=False))
    assert curve_io.to_bytes(curves, "xy").decode().splitlines()[:3] == ["0.0 0.0", "1.0 0.0", "1.0 1.0"]


@pytest.mark.parametrize("text, where", [
    ("v 0 0 0\nv 1 0 0\nl 1 5\n", "line 3"),
    ("v 0 0 0\nv 1 x 0\nv 2 0 0\nl 1 2 3\n", "line 2"),
    ("v 0 0 0\nv 1 0 0\nv 1 1 0\nf 1 2 3\nl 1 2\n", "faces"),
    ("v 0 0 0\nv 1 0 0\n", "no polyline"),
])
def test_bad_obj_curves_name_the_line(tmp_path, text, where):
    path = tmp_path / "bad.obj"
    path.write_text(text)
    with pytest.raises(MeshError, match=where):
        curve_io.read_curves(path)


def test_bad_text_curve_is_a_one_line_error(tmp_path):
    path = tmp_path / "bad.xy"
    path.write_text("0 0\n1 0\n1 nan\n")
    msg = one_line_error(run("filter", path, "-o", tmp_path / "o.xy", "--heat", "1"))
    assert str(path) in msg and "line 3" in msg
    assert not (tmp_path / "o.xy").exists()


def test_a_mesh_obj_is_not_a_curve_file():
    assert curve_io.is_curve_file(HEART)
    assert not curve_io.is_curve_file(SAMPLES / "suzanne.obj")


# --------------------------------------------------------------------------- codec


def test_encode_decode_keeps_counts_order_and_closedness(tmp_path):
    curves = [wobbly(301, True), wobbly(40, False, seed=3), wobbly(4, True, seed=4)]
    src = tmp_path / "three.obj"
    curve_io.write_curves(src, curves)
    ok("encode", src, "-o", tmp_path / "c.spc", "--step", "1e-4")
    ok("decode", tmp_path / "c.spc", "-o", tmp_path / "d.obj")
    back = curve_io.read_curves(tmp_path / "d.obj")
    assert [(len(c), c.closed) for c in back] == [(301, True), (40, False), (4, True)]
    d = diagonal(np.concatenate([c.points for c in curves]))
    for a, b in zip(curves, back):
        # A step s moves a coordinate by at most (1 - rounding offset) s.
        assert np.abs(a.points - b.points).max() <= 0.75e-4 * d * np.sqrt(len(a))
        assert np.sqrt(np.mean(np.sum((a.points - b.points) ** 2, axis=1))) <= 1e-4 * d


def test_info_describes_a_curve_file(tmp_path):
    # Before, info read a curve container as a mesh: "parameter section is truncated".
    curves = [wobbly(301, True), wobbly(40, False, seed=3)]
    src = tmp_path / "two.obj"
    curve_io.write_curves(src, curves)
    ok("encode", src, "-o", tmp_path / "c.spc", "--step", "1e-4")
    record = json.loads(ok("info", tmp_path / "c.spc", "--json").stdout)
    assert record["kind"] == "curves" and record["points"] == 341 and record["closed"] == [True, False]
    assert record["bytes"] == (tmp_path / "c.spc").stat().st_size
    table = ok("info", tmp_path / "c.spc").stdout
    assert "polylines           2 (1 closed, 1 open)" in table and "points              341" in table


def test_curve_container_sections_and_corruption():
    blob = encode([wobbly()], step=1e-3)
    sections = container.unpack(blob)
    assert set(sections) == {"CRVH", "CRVG"}
    damaged = bytearray(blob)
    damaged[-3] ^= 0xFF
    with pytest.raises(ContainerError):
        curve_codec.decode(bytes(damaged))
    with pytest.raises(ContainerError):
        curve_codec.decode(blob[:-5])


def test_truncation_keeps_cosine_sine_pairs():
    a = curve_codec.analyse([wobbly(100, True), wobbly(100, False)])
    assert curve_codec.kept_counts(a, 10).tolist() == [11, 10]
    counts, _ = curve_codec.quantize(a, 0.3, 1e-3)
    assert counts[0] % 2 == 1 or counts[0] == 100


def test_floor_401_points_at_1e3_keeps_point_rms(tmp_path):
    ok("encode", HEART, "-o", tmp_path / "h.spc", "--max-error", "1e-3")
    ok("decode", tmp_path / "h.spc", "-o", tmp_path / "h.xy")
    (a,) = curve_io.read_curves(HEART)
    (b,) = curve_io.read_curves(tmp_path / "h.xy")
    assert len(b) == 401
    rms = np.sqrt(np.mean(np.sum((a.points - b.points) ** 2, axis=1))) / diagonal(a.points)
    assert 3e-4 < rms <= 1e-3  # under the bound, and not far under it
    err = curve_metrics.polyline_error([a], [b])
    assert err["rms"] <= 1e-3


def test_rate_control_json_reports_the_polyline_distance(tmp_path):
    import json

    out = ok("encode", HEART, "-o", tmp_path / "h.spc", "--max-error", "1e-3", "--json").stdout
    report = json.loads(out)
    assert report["curves"] == 1 and report["points"] == 401 and report["error"]["rms"] <= 1e-3


# --------------------------------------------------------------------------- metric


def test_polyline_distance_is_point_to_segment():
    square = Curve(np.array([[0., 0, 0], [2, 0, 0], [2, 2, 0], [0, 2, 0]]), True)
    shifted = Curve(square.points + [0, 0, 0.1], True)
    err = curve_metrics.polyline_error([square], [shifted])
    assert np.isclose(err["rms_abs"], 0.1) and np.isclose(err["max_abs"], 0.1)
    # Denser points on the same square: zero distance, though no vertex matches.
    t = np.linspace(0, 1, 10, endpoint=False)[:, None]
    dense = np.concatenate([p + t * (q - p) for p, q in zip(square.points, np.roll(square.points, -1, 0))])
    assert curve_metrics.polyline_error([square], [Curve(dense, True)])["max_abs"] < 1e-12


def test_compare_of_curve_files(tmp_path):
    (a,) = curve_io.read_curves(HEART)
    b = Curve(a.points + [0, 0, 0.01], True)
    curve_io.write_curves(tmp_path / "b.obj", [b])
    table = ok("compare", HEART, tmp_path / "b.obj").stdout
    rms = float(next(l for l in table.splitlines() if l.startswith("rms ")).split()[2])
    assert np.isclose(rms, 0.01, rtol=1e-6)


# --------------------------------------------------------------------------- the seed's identities on the CLI


@pytest.mark.parametrize("K", [3, 21, 101])
def test_cli_lowpass_equals_numpy_truncated_dft(tmp_path, K):
    ok("filter", HEART, "-o", tmp_path / "low.obj", "--lowpass", K)
    (got,) = curve_io.read_curves(tmp_path / "low.obj")
    (x,) = curve_io.read_curves(HEART)
    F = np.fft.fft(x.points, axis=0)
    freq = np.fft.fftfreq(len(x.points), d=1.0 / len(x.points))
    F[np.abs(freq) > (K - 1) // 2] = 0  # DC plus the lowest (K-1)/2 frequency pairs
    expected = np.fft.ifft(F, axis=0).real
    assert got.closed and np.abs(got.points - expected).max() <= 1e-9 * diagonal(x.points)


def test_cli_smooth_steps_equal_eq8_filter(tmp_path):
    m = 10
    ok("smooth", HEART, "-o", tmp_path / "s.obj", "--method", "laplacian", "--iterations", m)
    (got,) = curve_io.read_curves(tmp_path / "s.obj")
    (x,) = curve_io.read_curves(HEART)
    n = len(x.points)
    k = np.arange(n)
    lam = 2 * np.sin(np.pi * np.minimum(k, n - k) / n) ** 2  # eq. 9, in numpy's FFT order
    expected = np.fft.ifft(np.fft.fft(x.points, axis=0) * ((1 - lam / 2) ** m)[:, None], axis=0).real
    assert np.abs(got.points - expected).max() <= 1e-9 * diagonal(x.points)
    # And the filter command with the same response gives the same contour.
    ok("filter", HEART, "-o", tmp_path / "f.obj", "--smooth-steps", m)
    (filtered,) = curve_io.read_curves(tmp_path / "f.obj")
    assert np.abs(filtered.points - got.points).max() <= 1e-9 * diagonal(x.points)


def test_cli_smoothing_converges_to_the_centroid(tmp_path):
    c = wobbly(40, True)
    src = tmp_path / "ring.obj"
    curve_io.write_curves(src, [c])
    centroid = c.points.mean(axis=0)
    lam2 = 2 * np.sin(np.pi / 40) ** 2  # the slowest mode (eq. 9)
    for m in (100, 3000):
        ok("smooth", src, "-o", tmp_path / "s.obj", "--method", "laplacian", "--iterations", m, "--force")
        (got,) = curve_io.read_curves(tmp_path / "s.obj")
        # Every non-constant mode shrinks at least by (1 - lam2/2) per step (eq. 8).
        assert np.linalg.norm(got.points - centroid) <= (1 - lam2 / 2) ** m * np.linalg.norm(c.points - centroid)
    assert np.abs(got.points - centroid).max() <= 1e-6 * diagonal(c.points)


def test_open_curve_smoothing_is_the_dct_filter(tmp_path):
    c = wobbly(200, False)
    src = tmp_path / "open.xyz"
    curve_io.write_curves(src, [c])
    ok("smooth", src, "--open", "-o", tmp_path / "s.xyz", "--method", "laplacian", "--iterations", 7)
    (got,) = curve_io.read_curves(tmp_path / "s.xyz", closed=False)
    from scipy.fft import dct, idct

    lam = 1 - np.cos(np.pi * np.arange(200) / 200)  # J(1,1,0)
    expected = idct(dct(c.points, norm="ortho", axis=0) * ((1 - lam / 2) ** 7)[:, None], norm="ortho", axis=0)
    assert np.abs(got.points - expected).max() <= 1e-9 * diagonal(c.points)


def test_enhance_and_custom_responses_on_a_curve(tmp_path):
    ok("filter", HEART, "-o", tmp_path / "e.obj", "--enhance", "2", "--band", "4:40")
    ok("filter", HEART, "-o", tmp_path / "r.obj", "--response", "exp(-5*lam)")
    ok("filter", HEART, "-o", tmp_path / "h.obj", "--heat", "5")
    (x,) = curve_io.read_curves(HEART)
    (r,) = curve_io.read_curves(tmp_path / "r.obj")
    (h,) = curve_io.read_curves(tmp_path / "h.obj")
    assert np.abs(r.points - h.points).max() <= 1e-12 * diagonal(x.points)
    (e,) = curve_io.read_curves(tmp_path / "e.obj")
    C0 = curve_transform.analyse(x.points, True)
    C1 = curve_transform.analyse(e.points, True)
    # Band 4:40 rounded to whole pairs: indices 4..41 (1-based) doubled, the rest kept.
    gain = np.ones(len(C0))
    gain[3:41] = 2
    np.testing.assert_allclose(C1, C0 * gain[:, None], atol=1e-9 * diagonal(x.points))


def test_plot_of_a_curve_spectrum(tmp_path):
    ok("filter", HEART, "-o", tmp_path / "low.obj", "--lowpass", "21", "--plot", tmp_path / "spectrum.png")
    assert (tmp_path / "spectrum.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_library_filter_matches_cli_lowpass():
    (x,) = curve_io.read_curves(HEART)
    from spectralc.filtering import lowpass_response

    (y,) = curve_filtering.spectral_filter([x], lowpass_response(20))  # rounds up to 21: whole pairs
    (z,) = curve_filtering.spectral_filter([x], lowpass_response(21))
    assert np.array_equal(y.points, z.points)


def _decode_as_documented(blob):
    """docs/container.md's recipe, with explicit basis vectors (no spectralc transform)."""
    import struct

    from spectralc import entropy, varint

    sections = container.unpack(blob)
    head = sections["CRVH"]
    version, _, step, ox, oy, oz, diag = struct.unpack_from("<BBd3dd", head)
    assert version == 1
    n_curves = head[42]  # one-byte varint: fewer than 128 polylines here
    table = varint.unpack(head[43:], 3 * n_curves).astype(int).reshape(-1, 3)
    ctx, n_ctx = entropy.band_contexts(table[:, 0], table[:, 2], n_axes=3)
    levels = entropy.decode_integers(sections["CRVG"], ctx.ravel(), n_ctx).reshape(-1, 3)
    out, at = [], 0
    for n, closed, k in table:
        c = np.zeros((n, 3))
        c[:k] = levels[at : at + k] * step * diag
        at += k
        j = np.arange(n)
        if closed:
            E = np.zeros((n, n))
            E[:, 0] = 1 / np.sqrt(n)
            for f in range(1, (n + 1) // 2):
                E[:, 2 * f - 1] = np.sqrt(2 / n) * np.cos(2 * np.pi * f * j / n)
                E[:, 2 * f] = np.sqrt(2 / n) * np.sin(2 * np.pi * f * j / n)
            if n % 2 == 0:
                E[:, n - 1] = (-1.0) ** j / np.sqrt(n)
        else:
            i = np.arange(n)
            E = np.sqrt((2 - (i == 0)) / n)[None, :] * np.cos(np.pi * i[None, :] * (j[:, None] + 0.5) / n)
        out.append((E @ c + [ox, oy, oz], bool(closed)))
    return out


def test_a_third_party_decodes_a_curve_file_from_the_spec():
    curves = [wobbly(51, True), wobbly(50, True, seed=5), wobbly(30, False, seed=6)]
    blob = encode(curves, step=1e-4)
    for (P, closed), c in zip(_decode_as_documented(blob), curve_codec.decode(blob)):
        assert closed == c.closed and np.abs(P - c.points).max() < 1e-12


@pytest.mark.parametrize("args, words", [
    (("decode", "{spc}", "-o", "{tmp}/x.ply"), "curves are written as OBJ or text"),
    (("encode", HEART, "-o", "{tmp}/y.spc", "--target-bpv", "3"), "--target-bpv"),
    (("smooth", HEART, "-o", "{tmp}/z.obj", "--method", "implicit"), "implicit"),
    (("filter", HEART, "-o", "{tmp}/w.obj", "--lowpass", "1000"), "1000"),
])
def test_curve_refusals_are_one_line_errors(tmp_path, args, words):
    spc = tmp_path / "h.spc"
    ok("encode", HEART, "-o", spc, "--step", "1e-3")
    result = run(*[str(a).format(spc=spc, tmp=tmp_path) for a in args])
    assert words in one_line_error(result)
    assert {p.name for p in tmp_path.iterdir()} == {"h.spc"}


def test_batch_encode_mixes_meshes_and_curves(tmp_path):
    ok("encode", SAMPLES / "suzanne.obj", HEART, "-d", tmp_path, "--step", "1e-3")
    assert curve_codec.is_curve_container(container.unpack((tmp_path / "heart.spc").read_bytes()))
    assert not curve_codec.is_curve_container(container.unpack((tmp_path / "suzanne.spc").read_bytes()))


def test_the_sample_contour_is_what_its_script_makes():
    import importlib.util

    spec = importlib.util.spec_from_file_location("make_heart", HEART.parent / "make_heart.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    assert curve_io.to_bytes([module.heart()], "obj") == HEART.read_bytes()
