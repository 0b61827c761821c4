"""Exceptions shown to users.

Every error that a user can cause (a bad file, a bad option) is raised as a
:class:`PsychodriveError` whose message names the file, row, column or key at
fault and what was expected. The command-line front ends print the message and
exit with status 2; nothing is written.
"""

from __future__ import annotations

__all__ = ["PsychodriveError", "InputError", "StudyDefinitionError", "shown"]


class PsychodriveError(Exception):
    """An error caused by user input, with a message fit to show the user."""


class InputError(PsychodriveError):
    """A data file (questionnaire, trace, metrics table, model file) is unusable."""


class StudyDefinitionError(PsychodriveError):
    """A ``study.toml`` does not follow the schema."""


def shown(value: object, n: int = 40) -> str:
    """``repr(value)`` for a message, cut to about ``n`` characters (a 140 kB cell was
    echoed in full): ``'xxxx…' (140000 characters)``."""
    text = value if isinstance(value, str) else repr(value)
    if len(text) <= n:
        return repr(value)
    return f"{text[:n]!r}… ({len(text)} characters)"
