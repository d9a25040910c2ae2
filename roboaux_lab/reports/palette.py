"""One colour per arm, the same in every figure.

The thesis' plotter (``confidence_plotter.py``) coloured its keywords in order black, blue, red,
lime, cyan, orange; the six arms of figure 5 keep exactly those colours here, in every figure. Other
arms get further colours from a fixed list, deterministically (by a hash of the label, so a label's
colour does not depend on which other arms a study happens to hold).
"""

from __future__ import annotations

import zlib
from collections.abc import Iterable

THESIS_ORDER = ("no aux", "tc", "prop", "caus", "repeat", "predict")
"""Figure 5's arms in the thesis' legend order."""

FIXED: dict[str, str] = {
    "no aux": "black",
    "tc": "blue",
    "prop": "red",
    "caus": "lime",
    "repeat": "cyan",
    "predict": "orange",
    "all": "darkviolet",
    # figure 4: causality on one representation; "both" is the caus arm of figure 5 (same config)
    "caus (both)": "lime",
    "caus (actor)": "darkgreen",
    "caus (critic)": "goldenrod",
}

EXTRA = (
    "#e377c2",
    "#8c564b",
    "#7f7f7f",
    "#bcbd22",
    "#17becf",
    "#9467bd",
    "#1f77b4",
    "#d62728",
    "#2ca02c",
    "#ff7f0e",
    "#393b79",
    "#637939",
    "#8c6d31",
    "#843c39",
)
"""Colours for arms the thesis did not have (tab10 and tab20b shades; none equals a fixed colour)."""

SEED_COLOURS = ("#1b9e77", "#d95f02", "#7570b3", "#e7298a", "#66a61e", "#e6ab02")
"""Figure 7 colours seeds, not arms: a qualitative set (ColorBrewer Dark2) that avoids the arm colours."""


def arm_colour(label: str) -> str:
    """The colour of one arm label: the thesis colour if it has one, else a stable extra colour."""
    if label in FIXED:
        return FIXED[label]
    return EXTRA[zlib.crc32(label.encode()) % len(EXTRA)]


def arm_palette(labels: Iterable[str]) -> dict[str, str]:
    """label -> colour for every label given (see :func:`arm_colour`).

    Two extra labels that hash to the same colour are separated: the later one (in sorted order)
    takes the next free extra colour, so a figure never shows two arms in one colour.
    """
    out: dict[str, str] = {}
    used: set[str] = set()
    labels = list(dict.fromkeys(labels))
    for label in labels:
        if label in FIXED:
            out[label] = FIXED[label]
            used.add(FIXED[label])
    for label in sorted(lab for lab in labels if lab not in FIXED):
        start = zlib.crc32(label.encode()) % len(EXTRA)
        for i in range(len(EXTRA)):
            colour = EXTRA[(start + i) % len(EXTRA)]
            if colour not in used:
                break
        out[label] = colour
        used.add(colour)
    return {label: out[label] for label in labels}


DISTINCT = (
    "#1f77b4",
    "#d62728",
    "#2ca02c",
    "#ff7f0e",
    "#9467bd",
    "#8c564b",
    "#e377c2",
    "#17becf",
    "#bcbd22",
    "#7f7f7f",
)
"""tab10 in its own order: neighbours contrast (EXTRA's hash order may put two browns side by side)."""


def ordered_palette(labels: Iterable[str]) -> dict[str, str]:
    """label -> colour: the thesis colour where a label has one, else the next of :data:`DISTINCT`
    in the order given (``report profiles``: a study's arms, in file order, so stable per study)."""
    labels = list(dict.fromkeys(labels))
    free = [c for c in (*DISTINCT, *EXTRA) if c not in {FIXED[lab] for lab in labels if lab in FIXED}]
    out = {}
    for label in labels:
        out[label] = FIXED[label] if label in FIXED else free.pop(0) if free else arm_colour(label)
    return out


def arm_order(labels: Iterable[str]) -> list[str]:
    """Labels in legend order: the thesis' arms first (no aux, tc, ... predict, all), then the rest sorted."""
    known = [*THESIS_ORDER, "all", "caus (actor)", "caus (critic)", "caus (both)"]
    labels = set(labels)
    return [lab for lab in known if lab in labels] + sorted(labels - set(known))
