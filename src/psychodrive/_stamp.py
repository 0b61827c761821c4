"""The small grey note in a figure's lower right corner that says what its data are
(reconstructed ratings, reconstructed simulator maps): one style for both packages, without
importing the plotting modules."""

from __future__ import annotations

from typing import Any


def stamp(fig: Any, text: str) -> None:
    """Write ``text`` small and grey in the lower right corner of ``fig``.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
        The laid-out figure.
    text : str
        The note.
    """
    fig.text(0.995, 0.003, text, ha="right", va="bottom", fontsize=6.5, color="#777777")
