"""What every figure says about itself beyond its axes: which fidelity profile its runs ran under."""

from __future__ import annotations

from matplotlib.figure import Figure
from matplotlib.font_manager import FontProperties

NOTE_COLOUR = "0.35"


def profile_note(fig: Figure, profile: str, extra: str = "") -> str:
    """Say ``profile: code`` (and ``extra``) above the figure: as the title of its legend, which
    constrained layout keeps clear of the panels, else as a left-aligned suptitle. Returns the text
    ("" when the profile is unknown: nothing is drawn)."""
    text = "; ".join(t for t in (f"profile: {profile}" if profile else "", extra) if t)
    if not text:
        return text
    if fig.legends:
        legend = fig.legends[0]
        legend.set_title(text, prop=FontProperties(size="small"))
        legend.get_title().set_color(NOTE_COLOUR)
    else:
        fig.suptitle(text, x=0.01, ha="left", fontsize="small", fontweight="normal", color=NOTE_COLOUR)
    return text
