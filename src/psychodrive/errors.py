"""Exceptions shown to users.

Every error that a user can cause (a bad file, a bad option) is raised as a
:class:`PsychodriveError` whose message names the file, row, column or key at
fault and what was expected. The command-line front ends print the message and
exit with status 2; nothing is written.
"""

from __future__ import annotations

__all__ = [
    "PsychodriveError",
    "InputError",
    "StudyDefinitionError",
    "number_text",
    "shown",
    "written_alike",
]


class PsychodriveError(Exception):
    """An error caused by user input, with a message fit to show the user."""


class InputError(PsychodriveError):
    """A data file (questionnaire, trace, metrics table, model file) is unusable."""


class StudyDefinitionError(PsychodriveError):
    """A ``study.toml`` does not follow the schema."""


def shown(value: object, n: int = 40) -> str:
    """A value for a message, cut to about ``n`` characters (a 140 kB cell was echoed in
    full): strings quoted (``'xxxx'… (140000 characters)``), numbers and other values as
    written (numpy scalars as plain numbers)."""
    if hasattr(value, "item") and not isinstance(value, str):
        try:
            value = value.item()  # np.float64(1e+300) -> 1e+300
        except (TypeError, ValueError):
            pass
    if isinstance(value, str):
        if len(value) <= n:
            return repr(value)
        return f"{value[:n]!r}… ({len(value)} characters)"
    text = repr(value)
    return text if len(text) <= n else f"{text[:n]}… ({len(text)} characters)"


def number_text(value: float) -> str:
    """A number for a message: ``:g`` where that is exact, else the shortest exact
    spelling (a refused 5.0000001 was shown as "got 5", inside its own range; options review)."""
    v = float(value)
    g = f"{v:g}"
    return g if float(g) == v or v != v else repr(v)  # repr: the shortest exact spelling


def written_alike(values: list[float], spec: str) -> dict[str, list[float]]:
    """The texts that two or more ``values`` share when written with the format ``spec``
    (file and table names, CSV cells), each with those values, in order of appearance;
    empty if every value is written apart (30 and 30.000001 at ``g`` had written one trace
    over the other)."""
    groups: dict[str, list[float]] = {}
    for v in values:
        groups.setdefault(format(v, spec), []).append(v)
    return {text: vs for text, vs in groups.items() if len(vs) > 1}
