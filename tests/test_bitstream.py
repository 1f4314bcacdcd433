"""The container's version rule for optional sections (format version 3), on real encodes."""

import numpy as np
import pytest

import spectralc
from spectralc import bitstream, container
from spectralc.errors import ContainerError

from meshgen import noisy, sphere


def bumpy_sphere(subdivisions):
    return noisy(*sphere(subdivisions), sigma=0.005)


@pytest.fixture(scope="module")
def blob():
    V, F = bumpy_sphere(2)
    return spectralc.encode(V, F, step=1e-3)


def test_a_file_without_optional_sections_stays_version_2(blob):
    assert container.version(blob) == 2


def test_an_optional_section_makes_version_3_and_the_geometry_is_unchanged(blob, monkeypatch):
    monkeypatch.setitem(bitstream.OPTIONAL_TAGS, "TEST", "tests")
    sections = container.unpack(blob)
    v3 = bitstream.assemble({**sections, "TEST": b"payload"}, version=2)
    assert container.version(v3) == 3
    assert list(container.unpack(v3))[-1] == "TEST"
    version, read, complete = bitstream.read_sections(v3)
    assert (version, read["TEST"], complete) == (3, b"payload", True)
    V2, F2 = spectralc.decode(blob)
    V3, F3 = spectralc.decode(v3)
    np.testing.assert_array_equal(V2, V3)
    np.testing.assert_array_equal(F2, F3)


def test_a_section_the_version_does_not_define_is_refused(blob, monkeypatch):
    monkeypatch.setitem(bitstream.OPTIONAL_TAGS, "TEST", "tests")
    sections = container.unpack(blob)
    foreign_v2 = container.pack({**sections, "TEST": b"x"}, version=2)
    with pytest.raises(ContainerError, match="unknown section 'TEST' in a version-2 file"):
        spectralc.decode(foreign_v2)
    foreign_v3 = container.pack({**sections, "ZZZZ": b"x"}, version=3)
    with pytest.raises(ContainerError, match="unknown section 'ZZZZ'"):
        spectralc.decode(foreign_v3)


def test_version_1_cannot_carry_optional_sections(blob, monkeypatch):
    monkeypatch.setitem(bitstream.OPTIONAL_TAGS, "TEST", "tests")
    v1 = spectralc.encode(*bumpy_sphere(2), step=1e-3, progressive=False)
    with pytest.raises(ValueError, match="need format version 3"):
        bitstream.assemble({**container.unpack(v1), "TEST": b"x"}, version=1)
