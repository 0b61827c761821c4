"""Rich tables for an 80-column terminal, shared by the ``driveoff-sim`` commands."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import pandas as pd

__all__ = ["terminal_table", "number_cell"]


def number_cell(value: Any, digits: int) -> str:
    """``value`` with ``digits`` decimals; ``–`` when missing or not finite."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        return "–"
    return f"{v:.{digits}f}" if math.isfinite(v) else "–"


def terminal_table(
    df: pd.DataFrame,
    columns: Sequence[tuple[str, str]],
    title: str,
    cell: Callable[[str, Any], str],
    *,
    group: str | None = None,
    left: Sequence[str] = ("em", "region"),
    padding: tuple[int, int] = (0, 1),
) -> Any:
    """A rich table of ``df``: ``(column, header)`` per column (a header may hold a line
    break and a unit in brackets), each cell rendered by ``cell(column, value)`` (rich
    markup allowed), a section per value of ``group``; columns in ``left`` are left-aligned.

    Returns
    -------
    rich.table.Table
    """
    from rich import box
    from rich.markup import escape
    from rich.table import Table

    t = Table(
        title=title, header_style="bold", box=box.SIMPLE_HEAD, padding=padding, show_edge=False
    )
    for c, head in columns:
        t.add_column(escape(head), justify="left" if c in left else "right")
    prev = None
    for _, r in df.iterrows():
        if group is not None and prev is not None and r[group] != prev:
            t.add_section()
        prev = r[group] if group is not None else None
        t.add_row(*(cell(c, r[c]) for c, _ in columns))
    return t
