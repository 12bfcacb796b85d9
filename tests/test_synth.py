"""Synthetic corpus: part generators, ABC-layout writer, read-back and sharpness agreement."""

from __future__ import annotations

import numpy as np
import pytest

from nerve_cad.synth import BASE_KINDS, SIZE_RANGE_MM, PartSpec, make_part

SEED = 7
N_PARTS = 20


@pytest.fixture(scope="module")
def parts():
    return [make_part(SEED, i) for i in range(N_PARTS)]


def test_parts_are_single_valid_solids_at_varied_scales(parts):
    from OCP.BRepCheck import BRepCheck_Analyzer

    sizes = []
    for solid, spec in parts:
        assert isinstance(spec, PartSpec)
        assert BRepCheck_Analyzer(solid.wrapped).IsValid(), spec.name
        assert len(solid.Solids()) == 1, spec.name
        assert solid.Volume() > 0, spec.name
        bb = solid.BoundingBox()
        side = max(bb.xlen, bb.ylen, bb.zlen)
        assert side == pytest.approx(spec.size_mm, rel=1e-3), spec.name
        assert SIZE_RANGE_MM[0] * 0.999 <= side <= SIZE_RANGE_MM[1] * 1.001
        sizes.append(side)
    assert max(sizes) / min(sizes) > 20, "sizes should span orders of magnitude"


def test_parts_vary_in_base_and_features(parts):
    bases = {spec.base for _, spec in parts}
    assert bases <= set(BASE_KINDS)
    assert len(bases) >= 5
    assert sum(len(spec.features) for _, spec in parts) >= N_PARTS
    assert len({spec.name for _, spec in parts}) == N_PARTS


def test_make_part_is_deterministic(parts):
    for i in (0, 3, 11):
        solid, spec = make_part(SEED, i)
        ref_solid, ref_spec = parts[i]
        assert spec == ref_spec
        assert len(solid.Edges()) == len(ref_solid.Edges())
        assert solid.Volume() == pytest.approx(ref_solid.Volume(), rel=1e-9)
    other = [make_part(SEED + 1, i)[1] for i in range(4)]
    assert [s.name for s in other] != [s.name for _, s in parts[:4]]


def test_generator_seed_accepted():
    a = make_part(np.random.default_rng(5), 2)[1]
    b = make_part(np.random.default_rng(5), 2)[1]
    assert a == b


def test_negative_index_rejected():
    with pytest.raises(ValueError, match="index"):
        make_part(1, -1)
