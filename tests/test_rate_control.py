"""Rate control: bounds met with the real metric, sizes met exactly, few measurements."""

import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

import spectralc
from spectralc import codec, rate_control
from spectralc.analysis import analyse, reconstruct
from spectralc.encoder import encode_analysis
from spectralc.cli import main
from spectralc.metrics import surface_error

SAMPLES = Path(__file__).resolve().parent.parent / "sample_meshes"


@pytest.fixture(scope="module")
def analysis():
    m = spectralc.read(SAMPLES / "fandisk.obj")
    return analyse(m.vertices, m.faces, keep_bases=True)


@pytest.mark.parametrize("bound", [1e-3, 2e-4])
def test_max_rms_error_is_met_by_the_decoded_file_without_waste(analysis, bound):
    r = rate_control.encode_for_error(analysis, bound)
    V, F = codec.decode(r.blob)
    measured = surface_error(analysis.vertices, analysis.faces, V, F, with_max=False)["rms"]
    assert measured <= bound
    assert measured >= 0.85 * bound  # not a needlessly fine step
    assert len(r.trials) <= rate_control.MAX_MEASUREMENTS
    # The Parseval prediction with the learnt ratio is close to the truth.
    assert abs(r.predicted - measured) / measured < 0.2


def test_hausdorff_bound(analysis):
    r = rate_control.encode_for_error(analysis, 3e-3, kind="hausdorff")
    V, F = codec.decode(r.blob)
    assert surface_error(analysis.vertices, analysis.faces, V, F)["max"] <= 3e-3


def test_target_size_is_met_and_nearly_filled(analysis):
    target = 6000
    r = rate_control.encode_for_size(analysis, target)
    assert len(r.blob) <= target
    # a step 3 % finer no longer fits: the search did not stop early
    assert len(encode_analysis(analysis, 1.0, r.step / 1.03)) > target


def test_impossible_size_is_a_clear_error(analysis):
    with pytest.raises(spectralc.errors.ParameterError, match="smallest file"):
        rate_control.encode_for_size(analysis, 100)


def test_reconstruct_without_kept_bases_matches(analysis):
    m = spectralc.read(SAMPLES / "fandisk.obj")
    lean = analyse(m.vertices, m.faces, keep_bases=False)
    a = reconstruct(analysis, 1.0, 1e-3)
    b = reconstruct(lean, 1.0, 1e-3)
    assert np.abs(a - b).max() < 1e-9 * analysis.diagonal


def test_parseval_error_is_the_decoded_vertex_error(analysis):
    V, _ = codec.decode(encode_analysis(analysis, 0.5, 2e-3, outlier_factor=0))
    vrms = np.sqrt(np.mean(np.sum((V - analysis.vertices) ** 2, axis=1))) / analysis.diagonal
    assert rate_control.ParsevalError(analysis, 0.5)(2e-3) == pytest.approx(vrms, rel=1e-9)


def test_cli_max_error_and_target_bpv(tmp_path):
    out = tmp_path / "f.spc"
    r = CliRunner().invoke(main, ["encode", str(SAMPLES / "fandisk.obj"), "-o", str(out), "--max-error", "5e-4",
                                  "--json"])
    assert r.exit_code == 0, r.output
    rep = json.loads(r.stdout)
    assert rep["error"]["rms_rel"] <= 5e-4 and rep["rate_control"]["trials"]
    r = CliRunner().invoke(main, ["encode", str(SAMPLES / "fandisk.obj"), "-o", str(out), "--force",
                                  "--target-bpv", "6", "--json"])
    rep = json.loads(r.stdout)
    assert rep["bpv"] <= 6 and out.stat().st_size == rep["bytes"]
    r = CliRunner().invoke(main, ["encode", str(SAMPLES / "fandisk.obj"), "-o", str(out), "--force",
                                  "--step", "1e-3", "--max-error", "1e-3"])
    assert r.exit_code == 2 and "only one of" in r.stderr


def test_searching_the_kept_fraction_never_loses_to_keeping_everything(analysis):
    bound = 1e-3
    joint = rate_control.encode_for_error(analysis, bound)
    full = rate_control.encode_for_error(analysis, bound, keep=1.0)
    assert joint.keep != 1.0  # a truncated spectrum won: the others were searched too
    assert len(joint.blob) <= len(full.blob)
    V, F = codec.decode(joint.blob)
    assert surface_error(analysis.vertices, analysis.faces, V, F, with_max=False)["rms"] <= bound
