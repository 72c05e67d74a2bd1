"""One mode's residues at every deflection -> rank-one factors ``c``, ``b`` that interpolate.

A mode's residue matrix ``r[out, in] = c[out] b[in]`` fixes its factors only up to one scale
per *connected* block of measured channels: ``F -> z1`` and ``V1a -> V1b`` say nothing about
each other unless a channel such as ``V1a -> z1`` links them.  When a link is missing or noise
(its optional channel fell below the coherence threshold at that deflection, or its residue is
within :data:`SIGNIFICANCE` standard errors of zero), a plain factorisation returns an arbitrary
split there: one block zeroed, or ``b[F]`` blown up by four decades while ``c[z1]`` goes to zero.
The plant interpolates ``b`` and ``c`` separately (PCHIP in the deflection), so such a split
makes products between tabulated deflections that no measurement had (a held-out ``F -> z1``
peak 28 dB too high, measured on the main job's bags).

:func:`mode_factors` therefore

1. keeps the residues at least :data:`SIGNIFICANCE` standard errors from zero, except those
   below :data:`LINK_SIGNIFICANCE` that would link two blocks the stronger residues form;
2. factors the deflections where they form one connected block
   (:func:`~flexhinge_fit.modal_fit.rank_one`);
3. at a deflection with several blocks, adds the cross entries between them, taken from the
   nearest deflection whose residues of at least :data:`LINK_SIGNIFICANCE` standard errors form
   one block, as weak pseudo-measurements (standard error equal to the value): they only fix
   the free scale between the blocks, never a measured entry.  A scale is never borrowed
   through a weak link: in one of the suite's bag sets a 2.2-sigma ``F -> V1b`` residue of the
   141 Hz piezo mode at 8.5 deg, lent to 0 deg, gave that mode a ``V1a -> z1`` coupling no bag
   had, and the fitted model predicted PPF at 0 deg at -16.7 dB instead of the rig's +5.5 dB;
4. where no deflection links the blocks, keeps the block the data support most (``(r /
   sigma)^2`` summed over its channels) and leaves the others out, with a note: a coupling the
   bags never showed is not invented.
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping, Sequence

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from flexhinge_fit.modal_fit import FittedMode, rank_one

__all__ = ["LINK_SIGNIFICANCE", "SIGNIFICANCE", "blocks", "mode_factors", "significant_residues"]

SIGNIFICANCE = 2.0
"""A residue counts as measured when ``|r| >= SIGNIFICANCE * sigma`` (its standard error)."""
LINK_SIGNIFICANCE = 5.0
"""A residue below ``LINK_SIGNIFICANCE * sigma`` does not link two blocks that the stronger
residues form: the standard errors are those the coherence implies, not the fit's model error,
and a residue that a neighbouring mode or a fitting artefact lends to a channel reaches a few of
them (the 2.1-sigma ``F -> V1b`` residue of the 146 Hz piezo mode at 5.7 deg, in one of the
suite's bag sets, made a factorisation that predicted PPF at -3.9 dB instead of the rig's
+14.8 dB)."""

Key = tuple[str, str]
Factors = tuple[dict[str, float], dict[str, float]]


def significant_residues(mode: FittedMode) -> tuple[dict[Key, float], dict[Key, float]]:
    """The residues of ``mode`` (and their standard errors) that are not noise."""
    z = {
        k: abs(r) / mode.residue_sigma[k]
        for k, r in mode.residues.items()
        if np.isfinite(mode.residue_sigma.get(k, np.nan)) and mode.residue_sigma[k] > 0
    }
    strong = [k for k, v in z.items() if v >= LINK_SIGNIFICANCE]
    block_of = {}
    for n, block in enumerate(blocks(strong)):
        block_of.update({("o", o): n for o, _ in block} | {("i", i): n for _, i in block})

    def weak_link(key: Key) -> bool:
        a, b = block_of.get(("o", key[0])), block_of.get(("i", key[1]))
        return z[key] < LINK_SIGNIFICANCE and a is not None and b is not None and a != b

    keep = [k for k, v in z.items() if v >= SIGNIFICANCE and not weak_link(k)]
    return {k: mode.residues[k] for k in keep}, {k: mode.residue_sigma[k] for k in keep}


def blocks(keys: Sequence[Key]) -> list[set[Key]]:
    """Channels ``(output, input)`` grouped into blocks linked by shared outputs or inputs
    (``scipy.sparse.csgraph.connected_components`` on the output-input graph)."""
    nodes = sorted({"o:" + o for o, _ in keys} | {"i:" + i for _, i in keys})
    index = {n: k for k, n in enumerate(nodes)}
    rows = [index["o:" + o] for o, _ in keys]
    cols = [index["i:" + i] for _, i in keys]
    graph = coo_matrix((np.ones(len(keys)), (rows, cols)), shape=(len(nodes), len(nodes)))
    _, label = connected_components(graph, directed=False)
    groups: dict[int, set[Key]] = {}
    for key, row in zip(keys, rows, strict=True):
        groups.setdefault(int(label[row]), set()).add(key)
    return sorted(groups.values(), key=lambda g: sorted(g))


def _strength(block: set[Key], residues: Mapping[Key, float], sigma: Mapping[Key, float]) -> float:
    """The evidence for a block: its residues' squared significance ``(r / sigma)^2``, summed."""
    return float(sum((residues[k] / sigma[k]) ** 2 for k in block))


def _borrow_links(
    parts: list[set[Key]],
    source: Factors,
    residues: dict[Key, float],
    sigma: dict[Key, float],
) -> bool:
    """Add the cross entries between ``parts`` from ``source``'s factors (weak: sigma = value)."""
    c_src, b_src = source
    out_block = {o: k for k, block in enumerate(parts) for o, _ in block}
    in_block = {i: k for k, block in enumerate(parts) for _, i in block}
    added = False
    for (out, ko), (inp, ki) in itertools.product(out_block.items(), in_block.items()):
        value = c_src.get(out, 0.0) * b_src.get(inp, 0.0)
        if ko != ki and value != 0.0 and (out, inp) not in residues:
            residues[(out, inp)] = value
            sigma[(out, inp)] = abs(value)
            added = True
    return added


def _anchor_factors(
    data: Mapping[float, tuple[dict[Key, float], dict[Key, float]]],
    outputs: Sequence[str],
    inputs: Sequence[str],
) -> dict[float, Factors]:
    """Factors of the residues of at least :data:`LINK_SIGNIFICANCE` standard errors, at the
    deflections where those form one block: the only scales between blocks worth lending."""
    anchors = {}
    for d, (residues, sigma) in data.items():
        strong = [k for k in residues if abs(residues[k]) >= LINK_SIGNIFICANCE * sigma[k]]
        if len(blocks(strong)) == 1:
            anchors[d] = rank_one(
                {k: residues[k] for k in strong}, {k: sigma[k] for k in strong}, outputs, inputs
            )
    return anchors


def mode_factors(
    modes: Mapping[float, FittedMode],
    outputs: Sequence[str],
    inputs: Sequence[str],
    label: str,
    notes: list[str],
) -> dict[float, Factors]:
    """Rank-one factors of one mode at every deflection, with the blocks' scales linked.

    Parameters
    ----------
    modes : mapping
        Deflection (deg) -> the mode fitted there.
    outputs, inputs : sequence of str
        Names of the factors' entries.
    label : str
        The mode's name, for the notes.
    notes : list of str
        Appended to: every deflection where blocks were linked from another or left out.

    Returns
    -------
    dict
        Deflection -> ``(c, b)``; the split between ``b`` and ``c`` is still free (one scale per
        mode and deflection) and is fixed by the caller.
    """
    data = {d: significant_residues(m) for d, m in modes.items()}
    parts = {d: blocks(list(data[d][0])) for d in modes}
    factors = {d: rank_one(*data[d], outputs, inputs) for d in modes if len(parts[d]) <= 1}
    anchors = _anchor_factors(data, outputs, inputs)
    for d in sorted(d for d in modes if len(parts[d]) > 1):
        residues, sigma = dict(data[d][0]), dict(data[d][1])
        names = " and ".join(sorted("/".join(sorted({i for _, i in b})) for b in parts[d]))
        nearest_first = sorted(anchors, key=lambda x: abs(x - d))
        source = next(
            (x for x in nearest_first if _borrow_links(parts[d], anchors[x], residues, sigma)),
            None,
        )
        if source is not None:
            notes.append(
                f"{label} at {d:g} deg: no measured channel links {names}; their relative "
                f"scale is taken from {source:g} deg"
            )
        still = blocks(list(residues))
        if len(still) > 1:
            strongest = max(still, key=lambda b: _strength(b, residues, sigma))
            dropped = sorted(k for b in still if b is not strongest for k in b)
            for key in dropped:
                del residues[key], sigma[key]
            notes.append(
                f"{label} at {d:g} deg: "
                + ", ".join(f"{i} -> {o}" for o, i in dropped)
                + " left out (no deflection links them to the mode's stronger channels)"
            )
        factors[d] = rank_one(residues, sigma, outputs, inputs)
    return {d: factors[d] for d in sorted(modes)}
