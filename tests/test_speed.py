"""The --speed presets: what they set, through the API and the CLI."""

from pathlib import Path

import pytest
from click.testing import CliRunner

import spectralc
from spectralc import attributes, codec
from spectralc.cli import main
from spectralc.errors import ParameterError

SAMPLES = Path(__file__).resolve().parent.parent / "sample_meshes"


def test_presets_set_the_patch_size_and_an_explicit_one_wins():
    assert codec.Settings().patch_size == codec.DEFAULT_PATCH_SIZE
    assert codec.Settings(speed="fast").patch_size == codec.SPEED_PATCH_SIZES["fast"]
    assert codec.Settings(speed="small", patch_size=450).patch_size == 450
    with pytest.raises(ParameterError, match="speed preset"):
        codec.Settings(speed="ludicrous")


def test_fast_preset_writes_smaller_patches_that_decode(tmp_path):
    src = SAMPLES / "spot.obj"
    runner = CliRunner()
    files = {}
    for speed in ("fast", "default"):
        out = tmp_path / f"{speed}.spc"
        result = runner.invoke(main, ["encode", str(src), "-o", str(out), "--step", "1e-3", "--speed", speed, "-q"])
        assert result.exit_code == 0, result.output
        files[speed] = out.read_bytes()
    mesh = spectralc.read(src)
    same = attributes.encode_mesh(mesh, codec.Settings(step=1e-3, patch_size=300)).blob
    assert files["fast"] == same
    fast, default = (codec.describe(files[s]) for s in ("fast", "default"))
    assert fast["patch_size"] == 300 and default["patch_size"] == codec.DEFAULT_PATCH_SIZE
    assert fast["n_patches"] > default["n_patches"]
    V, F = spectralc.decode(files["fast"])
    assert V.shape == mesh.vertices.shape


def test_unknown_preset_is_a_usage_error(tmp_path):
    result = CliRunner().invoke(main, ["encode", str(SAMPLES / "spot.obj"), "-o", str(tmp_path / "x.spc"),
                                       "--speed", "ludicrous"])
    assert result.exit_code == 2
    assert not (tmp_path / "x.spc").exists()
