"""Rank-one factors of a mode across deflections (``flexhinge_fit.mode_factors``): built from
known ``c``, ``b`` so that every expected product is computed independently of the code."""

from __future__ import annotations

import pytest

from flexhinge_fit.modal_fit import FittedMode
from flexhinge_fit.mode_factors import blocks, mode_factors

OUTPUTS = ("theta", "z1", "z2", "V1b", "V2b")
INPUTS = ("M", "F", "V1a", "V2a")
# the rig's parasitic mode at 0 deg: the F/z block and the piezo block differ by 5 decades
C_TRUE = {"z1": 0.1, "V1b": 6040.0, "V2b": 4230.0}
B_TRUE = {"F": 0.1, "V1a": 0.002, "V2a": 0.0014}


def _mode(channels, c=C_TRUE, b=B_TRUE, rel_sigma=1e-3, extra=None) -> FittedMode:
    residues = {(o, i): c[o] * b[i] for o, i in channels}
    residues.update(extra or {})
    sigma = {k: abs(v) * rel_sigma if v else 1e-9 for k, v in residues.items()}
    return FittedMode(56.4, 0.005, residues, sigma)


PIEZO = [("V1b", "V1a"), ("V2b", "V1a"), ("V1b", "V2a"), ("V2b", "V2a")]
LINKS = [("z1", "V1a"), ("z1", "V2a")]


def _products(factors):
    c, b = factors
    return {(o, i): c[o] * b[i] for o in OUTPUTS for i in INPUTS}


def test_blocks_are_linked_by_shared_outputs_and_inputs():
    found = {frozenset(b) for b in blocks([("z1", "F"), *PIEZO])}
    assert found == {frozenset({("z1", "F")}), frozenset(PIEZO)}
    assert len(blocks([("z1", "F"), *PIEZO, ("z1", "V1a")])) == 1


def test_a_missing_link_is_taken_from_the_nearest_linked_deflection():
    modes = {
        0.0: _mode([("z1", "F"), *PIEZO, *LINKS]),
        8.5: _mode([("z1", "F"), *PIEZO]),  # V1a -> z1 not measured there
    }
    notes: list[str] = []
    factors = mode_factors(modes, OUTPUTS, INPUTS, "parasitic_z", notes)
    for d in modes:
        got = _products(factors[d])
        for (o, i), truth in {
            (o, i): C_TRUE[o] * B_TRUE[i] for o in C_TRUE for i in B_TRUE
        }.items():
            assert got[(o, i)] == pytest.approx(truth, rel=1e-3), (d, o, i)
    assert notes == [
        "parasitic_z at 8.5 deg: no measured channel links F and V1a/V2a; their relative "
        "scale is taken from 0 deg"
    ]


def test_noise_does_not_link_blocks_and_an_unlinked_weak_block_is_left_out():
    # F -> z1 at 1e-4 (a fitting artefact beside a mode only the piezo pairs see) and a
    # V1a -> z1 residue within one standard error of zero: the blocks are never linked
    noise = {("z1", "V1a"): 1e-7}
    artefact = {("z1", "F"): 1e-4}
    modes = {0.0: _mode(PIEZO, extra={**artefact, **noise}), 8.5: _mode(PIEZO)}
    modes[0.0].residue_sigma[("z1", "V1a")] = 2e-7
    notes: list[str] = []
    factors = mode_factors(modes, OUTPUTS, INPUTS, "mode_153hz", notes)
    for d in modes:
        got = _products(factors[d])
        assert got[("z1", "F")] == 0.0 and got[("z1", "V1a")] == 0.0
        assert got[("V1b", "V1a")] == pytest.approx(C_TRUE["V1b"] * B_TRUE["V1a"], rel=1e-3)
    assert notes == [
        "mode_153hz at 0 deg: F -> z1 left out (no deflection links them to the mode's "
        "stronger channels)"
    ]


def test_a_scale_is_never_borrowed_through_a_weak_link():
    # one of the suite's bag sets: the 153 Hz piezo mode shows F -> z2 (7.3 sigma) and F -> z1
    # (3.3 sigma) at 0 deg, linked to the piezo block only by a 3.4-sigma F -> V1b; at 8.5 deg
    # its one F channel is a 2.2-sigma F -> V1b.  Lending 8.5 deg's F / piezo scale to 0 deg
    # would invent a V1a -> z coupling that no bag showed.
    c = {"V1b": 27.0, "V2b": 19.0}
    b = {"V1a": 27.0, "V2a": 19.0}
    at_0 = _mode(PIEZO, c=c, b=b, extra={("z2", "F"): 0.031, ("z1", "F"): 8.2e-5})
    at_0.residue_sigma.update({("z2", "F"): 0.031 / 7.3, ("z1", "F"): 8.2e-5 / 3.3})
    at_0.residues[("V1b", "F")], at_0.residue_sigma[("V1b", "F")] = 60.0, 60.0 / 3.4
    at_8 = _mode(PIEZO, c=c, b=b, extra={("V1b", "F"): 15.5})
    at_8.residue_sigma[("V1b", "F")] = 15.5 / 2.2
    notes: list[str] = []
    factors = mode_factors({0.0: at_0, 8.5: at_8}, OUTPUTS, INPUTS, "mode_153hz", notes)
    at_zero = _products(factors[0.0])
    for out in ("z1", "z2"):
        assert all(at_zero[(out, i)] == 0.0 for i in INPUTS), out
    assert at_zero[("V1b", "V1a")] == pytest.approx(27.0 * 27.0, rel=1e-3)
    # the 2.2-sigma residue is a measurement at its own deflection, and stays there
    assert _products(factors[8.5])[("V1b", "F")] == pytest.approx(15.5, rel=1e-2)
    assert notes == [
        "mode_153hz at 0 deg: F -> z1, F -> z2 left out (no deflection links them to the "
        "mode's stronger channels)"
    ]
