"""The container's version rules and version 4's compact framing and PARM, on real encodes."""

import dataclasses

import numpy as np
import pytest
import trimesh

import spectralc
from spectralc import bitstream, codec, container
from spectralc.errors import ContainerError
from spectralc.quantization import Quantizer

from meshgen import noisy, sphere


def bumpy_sphere(subdivisions):
    return noisy(*sphere(subdivisions), sigma=0.005)


@pytest.fixture(scope="module")
def blob():
    V, F = bumpy_sphere(2)
    return spectralc.encode(V, F, step=1e-3)


def low_poly_box():
    """``bench/bench_predictive.py``'s box subdivided twice: 98 vertices."""
    box = trimesh.creation.box(extents=(2.0, 1.0, 0.5)).subdivide().subdivide()
    return np.asarray(box.vertices, float), np.asarray(box.faces, np.int64)


def cylinder():
    """``bench/bench_predictive.py``'s 48-section cylinder: 98 vertices."""
    c = trimesh.creation.cylinder(radius=0.5, height=2.0, sections=48)
    return np.asarray(c.vertices, float), np.asarray(c.faces, np.int64)


@pytest.fixture(scope="module")
def small():
    """The 98-vertex box in the predictive mode and the 98-vertex cylinder in the spectral one."""
    box = codec.encode(*low_poly_box(), codec.Settings(step=1e-3, mode="predictive")).blob
    tube = codec.encode(*cylinder(), codec.Settings(step=1e-3, mode="spectral")).blob
    return {"predictive": box, "spectral": tube}


def test_new_files_are_version_4_and_omit_what_is_implied(blob):
    assert container.version(blob) == container.FORMAT_VERSION == 4
    stored = container.unpack(blob)
    version, sections, complete = bitstream.read_sections(blob)
    assert (version, complete) == (4, True)
    assert set(sections) == set(bitstream.SECTION_TAGS[4])
    params = bitstream.params_of(blob)
    for tag in bitstream.SECTION_TAGS[4]:
        implied = bitstream.implied_payload(tag, params, False)
        assert (tag in stored) == (implied is None or sections[tag] != implied), tag
    assert "SEED" not in stored and sections["SEED"] == bitstream.NO_SEEDS


def test_an_implied_section_written_out_decodes_the_same(blob):
    """Readers accept an implied section that is present (writers omit it)."""
    stored = container.unpack(blob)
    explicit = container.pack({**stored, "SEED": bitstream.NO_SEEDS}, 4)
    assert len(explicit) > len(blob)
    np.testing.assert_array_equal(spectralc.decode(explicit)[0], spectralc.decode(blob)[0])


def test_an_optional_section_follows_the_required_ones_and_the_geometry_is_unchanged(blob, monkeypatch):
    monkeypatch.setitem(bitstream.OPTIONAL_TAGS, "TEST", "tests")
    monkeypatch.setitem(container.SECTION_CODES, "TEST", 127)
    monkeypatch.setitem(container.SECTION_NAMES, 127, "TEST")
    with_test = bitstream.add_sections(blob, {"TEST": b"payload"})
    assert container.version(with_test) == 4
    assert list(container.unpack(with_test))[-1] == "TEST"
    version, read, complete = bitstream.read_sections(with_test)
    assert (version, read["TEST"], complete) == (4, b"payload", True)
    V2, F2 = spectralc.decode(blob)
    V3, F3 = spectralc.decode(with_test)
    np.testing.assert_array_equal(V2, V3)
    np.testing.assert_array_equal(F2, F3)
    # The old framing: the optional section makes a version-2 file version 3.
    v3 = bitstream.add_sections(bitstream.reframe(blob, 2), {"TEST": b"payload"})
    assert container.version(v3) == 3 and bitstream.read_sections(v3)[1]["TEST"] == b"payload"


def test_a_section_the_version_does_not_define_is_refused(blob, monkeypatch):
    monkeypatch.setitem(bitstream.OPTIONAL_TAGS, "TEST", "tests")
    sections = container.unpack(bitstream.reframe(blob, 2))
    foreign_v2 = container.pack({**sections, "TEST": b"x"}, version=2)
    with pytest.raises(ContainerError, match="unknown section 'TEST' in a version-2 file"):
        spectralc.decode(foreign_v2)
    foreign_v3 = container.pack({**sections, "ZZZZ": b"x"}, version=3)
    with pytest.raises(ContainerError, match="unknown section 'ZZZZ'"):
        spectralc.decode(foreign_v3)
    # Version 4: a code outside the table (a section a newer spectralc added).
    monkeypatch.setitem(container.SECTION_CODES, "ZZZZ", 126)
    foreign_v4 = container.pack({**container.unpack(blob), "ZZZZ": b"x"}, version=4)
    monkeypatch.delitem(container.SECTION_CODES, "ZZZZ")
    with pytest.raises(ContainerError, match="unknown section code 126"):
        spectralc.decode(foreign_v4)


def test_every_optional_tag_has_a_one_byte_code():
    codes = container.SECTION_CODES
    assert set(bitstream.OPTIONAL_TAGS) | set(bitstream.SECTION_TAGS[1]) <= set(codes)
    assert len(set(codes.values())) == len(codes)
    assert all(0 < code < container.CHECKPOINT_BIT for code in codes.values())


def test_version_1_cannot_carry_optional_sections(blob, monkeypatch):
    monkeypatch.setitem(bitstream.OPTIONAL_TAGS, "TEST", "tests")
    v1 = spectralc.encode(*bumpy_sphere(2), step=1e-3, progressive=False)
    assert container.version(v1) == 1
    with pytest.raises(ValueError, match="need format version 3 or 4"):
        bitstream.assemble({**container.unpack(v1), "TEST": b"x"}, version=1)


def test_a_version_2_file_reframed_is_the_same_mesh_and_back(blob):
    v2 = bitstream.reframe(blob, 2)
    assert container.version(v2) == 2 and len(v2) > len(blob)
    np.testing.assert_array_equal(spectralc.decode(v2)[0], spectralc.decode(blob)[0])
    assert bitstream.reframe(v2, 4) == blob


# --- the compact framing -----------------------------------------------------------


@pytest.mark.parametrize("mode", ["predictive", "spectral"])
def test_every_flipped_byte_is_caught_before_decoding(small, mode):
    """One CRC per checkpoint covers header, framing and payloads alike."""
    data = small[mode]
    for at in range(len(data)):
        bad = bytearray(data)
        bad[at] ^= 0x10
        with pytest.raises(ContainerError):
            container.unpack(bytes(bad))


@pytest.mark.parametrize("mode", ["predictive", "spectral"])
def test_every_truncation_is_an_error(small, mode):
    data = small[mode]
    for cut in range(len(data)):
        with pytest.raises(ContainerError):
            spectralc.decode(data[:cut])
    with pytest.raises(ContainerError, match="unexpected bytes"):
        spectralc.decode(data + b"\0")


def test_a_damaged_tag_is_reported_as_damage_not_as_a_newer_file(small):
    """A code byte flipped to one no table has fails its checkpoint; only a verified unknown code is 'unknown'."""
    data = small["predictive"]
    conn_code_at = container.layout(data)["CONN"][0] - 2  # code byte, then a one-byte length
    for wrong in (0x00, 0x3F, container.SECTION_CODES["PARM"]):
        bad = bytearray(data)
        bad[conn_code_at] = wrong
        with pytest.raises(ContainerError, match="corrupted") as caught:
            container.unpack(bytes(bad))
        assert "unknown" not in str(caught.value) and "twice" not in str(caught.value)


def test_a_spectral_file_checkpoints_its_prefix_and_a_predictive_one_only_its_end(small):
    # Header 10 bytes (magic, version, section count); 4 bytes per checkpoint.
    assert container.overhead(small["predictive"]) == 10 + 4
    assert container.overhead(small["spectral"]) == 10 + 2 * 4
    cut = container.layout(small["spectral"])["GEOM"][0]
    V, F = spectralc.decode(small["spectral"][:cut], partial=True)
    assert len(F) == len(cylinder()[1])


def test_the_fixed_cost_of_a_small_file(small):
    """What a 98-vertex file pays besides its payloads of connectivity and geometry: 3.5-4 bpv, not 15-16.

    Header and checkpoints, PARM, two bytes of framing per other section
    (version 3 paid 20 + 12 per section + 77 of PARM, 5 empty sections for a
    predictive file, and the empty SEED and OUTL for a spectral one: 185 and 203 bytes).
    """
    for mode, bound in (("predictive", 43), ("spectral", 49)):
        info = codec.describe(small[mode])
        fixed = info["container_bytes"] + info["sections"]["PARM"] + 2 * (len(info["sections"]) - 1)
        assert fixed <= bound, (mode, info["sections"])
        assert sum(info["sections"].values()) + info["container_bytes"] == len(small[mode])


def test_an_unknown_version_is_refused_with_its_number(small):
    future = bytearray(small["predictive"])
    future[8] = 5
    with pytest.raises(ContainerError, match="unsupported container version 5"):
        spectralc.decode(bytes(future))


# --- the compact PARM --------------------------------------------------------------


def _params(**fields):
    base = dict(n_vertices=98, n_faces=192, n_patches=1, patch_size=600, laplacian="kirchhoff",
                quantizer=Quantizer(1e-3, 3.0), origin=np.zeros(3), keep=1.0, metis="2025.2.2")
    return bitstream.Params(**{**base, **fields})


@pytest.mark.parametrize("fields, size", [
    (dict(), 1 + 2 + 1 + 2 + 1 + 16),                     # one patch, at the origin, all kept: 23 bytes
    (dict(origin=np.array([0.5, 0.0, -0.0])), 23 + 16),  # -0.0 is kept as such
    (dict(keep=0.3, laplacian="tutte"), 23 + 8),
    (dict(keep=40), 23 + 8),
    (dict(n_vertices=6000, n_patches=11, origin=np.array([1.0, 2.0, 3.0])), 24 + 24 + 9),
])
def test_the_compact_parm_round_trips_and_stores_only_what_is_not_implied(fields, size):
    params = _params(**fields)
    payload = bitstream.pack_params(params, 4)
    assert len(payload) == size
    back = bitstream.unpack_params(payload, 4)
    expected = params.as_dict()
    if not bitstream.runs_metis(params.n_vertices, params.patch_size):
        expected["metis"] = ""  # the decoder runs no METIS: nothing to name
    assert back.as_dict() == expected
    assert np.array_equal(np.signbit(back.origin), np.signbit(params.origin))
    assert bitstream.unpack_params(bitstream.pack_params(params, 2), 2).as_dict() == params.as_dict()


def test_a_malformed_compact_parm_is_refused():
    payload = bitstream.pack_params(_params(n_vertices=6000, n_patches=11, keep=0.5), 4)
    form_at = 2 + 2 + 1 + 2  # after the varints 6000, 192, 11, 600
    for bad in (payload[:-1], payload + b"\0", payload[:form_at],
                payload[:form_at] + bytes([payload[form_at] | bitstream.COMPACT_RESERVED_BITS]) + payload[form_at + 1:],
                payload[:form_at] + bytes([payload[form_at] | 0x03]) + payload[form_at + 1:],
                b"\xff" * 6):
        with pytest.raises(ContainerError):
            bitstream.unpack_params(bad, 4)


def test_the_first_checksum_probes_are_those_of_the_whole_set():
    """The decoder of a progressive file checks one probe sum and makes only its three columns."""
    full = bitstream.checksum_probes(1000)
    assert full.shape == (1000, 3 * bitstream.CHECKSUM_PROBES)
    for count in range(1, bitstream.CHECKSUM_PROBES + 1):
        assert np.array_equal(bitstream.checksum_probes(1000, count), full[:, : 3 * count])


def test_a_vertex_count_the_file_cannot_back_is_refused_before_the_partition(blob, monkeypatch):
    """A header and connectivity claiming many unreferenced vertices, with no patch (KEEP byte) for them."""
    from spectralc import connectivity, partition

    version, sections, _ = bitstream.read_sections(blob)
    params = bitstream.unpack_params(sections["PARM"], version)
    faces, n = connectivity.decode(sections["CONN"])
    extra = 50_000  # each would be a patch of its own: 50,000 patches the file has no byte for
    conn, _ = connectivity.encode(faces, n + extra)
    claimed = dataclasses.replace(params, n_vertices=n + extra)
    forged = bitstream.assemble({**sections, "CONN": conn, "PARM": bitstream.pack_params(claimed, version)}, version)
    assert connectivity.decode(container.unpack(forged)["CONN"])[1] == n + extra  # the two counts agree

    def partitioned(*args, **kwargs):
        raise AssertionError("the decoder partitioned a vertex count the file does not back")

    monkeypatch.setattr(partition, "partition", partitioned)
    with pytest.raises(ContainerError, match="vertex count is not backed"):
        spectralc.decode(forged)
