"""The codec façade: one settings object, one default policy, the public API's options, one meaning of a kept count."""

import numpy as np
import pytest
from click.testing import CliRunner

import spectralc
from spectralc import codec, filtering
from spectralc.analysis import analyse, kept_counts
from spectralc.cli import main
from spectralc.errors import ParameterError
from spectralc.quantization import Quantizer

import meshgen


@pytest.fixture(scope="module")
def sphere():
    return meshgen.sphere(2)


def test_default_policy_is_decided_by_the_settings():
    assert codec.Settings().rate == ("error", codec.DEFAULT_MAX_ERROR)
    assert codec.Settings().keep == codec.DEFAULT_KEEP
    assert codec.Settings(step=1e-3).rate is None and codec.Settings(step=1e-3).keep == codec.DEFAULT_KEEP
    assert codec.Settings(bits=11).rate is None
    # A bound or a size asked for: rate control searches the kept count too, unless it is given.
    assert codec.Settings(max_error=1e-3).keep is None
    assert codec.Settings(target_size=5000).rate == ("size", 5000)
    assert codec.Settings(target_bpv=2, keep=0.5).keep == 0.5


@pytest.mark.parametrize("options", [
    dict(step=1e-3, bits=10), dict(max_error=1e-3, target_bpv=2), dict(step=-1.0), dict(step=float("nan")),
    dict(bits=0), dict(bits=31), dict(keep=0), dict(keep=1.5), dict(keep=-2), dict(laplacian="cotangent"),
    dict(patch_size=1), dict(patch_size=20001), dict(error_kind="mean"), dict(target_size=0), dict(workers=0),
])
def test_settings_reject_bad_options_before_any_work(options):
    with pytest.raises(ParameterError):
        codec.Settings(**options)


def test_public_encode_has_the_cli_options_and_writes_the_cli_bytes(sphere, tmp_path):
    V, F = sphere
    path = tmp_path / "s.obj"
    spectralc.write(path, V, F)
    mesh = spectralc.read(path)
    for option, value in (("bits", "10"), ("step", "2e-3")):
        out = tmp_path / f"{option}.spc"
        assert CliRunner().invoke(main, ["encode", str(path), "-o", str(out), f"--{option}", value, "-q"]).exit_code == 0
        number = int(value) if option == "bits" else float(value)
        assert spectralc.encode(mesh.vertices, mesh.faces, **{option: number}) == out.read_bytes()


def test_bits_mean_a_grid_over_the_longest_side(sphere):
    V, F = sphere
    result = codec.encode(V, F, codec.Settings(bits=10, workers=1))
    q = Quantizer.from_bits(10, V)
    assert result.step == pytest.approx(np.ptp(V, axis=0).max() / 1023 / np.linalg.norm(np.ptp(V, axis=0)))
    assert spectralc.bitstream.read_params(result.blob)["step"] == q.step
    assert result.rate_control is None


def test_target_size_through_the_public_api(sphere):
    V, F = sphere
    result = codec.encode(V, F, codec.Settings(target_size=1500, keep=1.0, workers=1))
    assert len(result.blob) <= 1500
    assert result.rate_control is not None and result.rate_control.error["rms"] > 0


def test_one_means_everything_for_the_codec_and_the_filter(sphere):
    V, F = sphere
    a = analyse(V, F, patch_size=60, workers=1)
    sizes = np.array([len(m) for m in a.members])
    assert np.array_equal(kept_counts(a, 1), sizes)  # the --keep 1 of the CLI
    assert filtering.lowpass_response(1).needed(len(V)) == len(V)  # --lowpass 1: it kept one coefficient before
    # Fractions round up the same way in both (the codec's KEEP table fixes the rule).
    k = filtering.lowpass_response(0.3).needed(len(V))
    assert k == int(np.ceil(0.3 * len(V)))
    filtered = filtering.spectral_filter(V, F, filtering.lowpass_response(1))
    assert np.allclose(filtered, V)
