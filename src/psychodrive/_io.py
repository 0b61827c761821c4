"""Outputs: atomic file writes, the checks that an output replaces nothing it must not
(a command's input, a study's files, another command's outputs, a read-only file),
staged multi-file outputs, locking and hashing. Input files are read by
:mod:`psychodrive._read`.

Files are written to a temporary file in the destination folder, flushed and
fsynced, then renamed over the destination (``os.replace`` is atomic on POSIX),
so a reader sees either the old or the new file, never a half-written one.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import hashlib
import json
import math
import os
import tempfile
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

import pandas as pd

#: What a path that is neither a file nor a folder is called in messages.
NOT_REGULAR = "not a regular file (a device, pipe or socket)"


def _is_special(path: Path) -> bool:
    """``path`` (through links) exists and is neither a file nor a folder: a device, pipe
    or socket, which no output may replace (run as root, ``--out /dev/null`` had replaced
    the system's /dev/null with a plain file; fuzz review)."""
    return path.exists() and not path.is_file() and not path.is_dir()


__all__ = [
    "atomic_write_bytes",
    "atomic_write_text",
    "atomic_write_csv",
    "atomic_write_json",
    "csv_text",
    "json_text",
    "file_lock",
    "dir_lock",
    "check_out_folder",
    "check_out_file",
    "check_out_outputs",
    "check_not_input",
    "check_foreign_outputs",
    "check_writable_folders",
    "check_replaceable",
    "read_only_file",
    "written_summary",
    "StagedOutputs",
    "sha256_bytes",
    "sha256_file",
]


def check_out_folder(
    path: str | os.PathLike[str], option: str = "--out", shown: str | None = None
) -> None:
    """Fail before any work if ``path`` cannot be (or become) a folder that can be written.

    ``shown`` is the path the message names after ``option`` (default: ``path``).

    Raises
    ------
    InputError
        Naming ``option`` and the path in the way (a file, or a broken symbolic link).
    """
    import tempfile

    from psychodrive.errors import InputError

    p = Path(path)
    label = f"{option} {shown if shown is not None else p}"
    for q in (p, *p.parents):
        if q.is_symlink() and not q.exists():
            raise InputError(f"{label}: {q} is a broken symbolic link")
        if q.exists():
            if not q.is_dir():
                raise InputError(f"{label}: {q} is a file, not a folder")
            # a real write, not os.access: a read-only mount, /proc or /sys, or a folder of
            # another user's was found only after the simulation (or analysis) before it
            try:
                os.rmdir(tempfile.mkdtemp(prefix=".probe-", dir=q))
            except OSError as exc:
                raise InputError(
                    f"{label}: cannot write into {q}: {exc.strerror or exc} (nothing was changed)"
                ) from None
            return


#: Files of a study folder (beside its ``study.toml``) that no output may overwrite.
STUDY_FILES = ("study.toml", "responses.csv", "manifest.json", "synth.toml", "readme.md")


def check_not_input(
    path: str | os.PathLike[str],
    inputs: tuple[str | os.PathLike[str], ...] = (),
    option: str = "--out",
) -> None:
    """Fail if the output ``path`` is one of the command's ``inputs`` or a study's stored file.

    Raises
    ------
    InputError
        Naming ``option``, the path and the file it would overwrite (``fit --out
        study/responses.csv`` replaced the study's ratings with a model file).
    """
    from psychodrive.errors import InputError

    p = Path(path)
    target = p.resolve()
    for i in inputs:
        same = Path(i).resolve() == target
        if not same and p.exists() and Path(i).exists():
            same = os.path.samefile(p, i)  # a hard link, or another spelling of the path
        if Path(i).exists() and same:
            raise InputError(
                f"{option} {p}: is the input file {i}; writing it would replace the input "
                "(choose another output)"
            )
    # case-insensitive file systems (macOS): Responses.csv is responses.csv
    if target.name.casefold() in STUDY_FILES and (target.parent / "study.toml").is_file():
        raise InputError(
            f"{option} {p}: would overwrite the {target.name} of the study in {target.parent} "
            "(choose another output)"
        )


def _model_doc(p: Path) -> dict | None:
    """The JSON of the existing file ``p`` if it is an objectivation model file (a JSON
    object whose ``format`` is the model format, as :func:`psychodrive.models.save_model`
    writes it; files above 20 MB are not read and count as none), else ``None``."""
    import json

    from psychodrive.models import MODEL_FORMAT

    try:
        if p.stat().st_size > 20_000_000:
            return None
        with open(p, "rb") as fh:
            if fh.read(64).lstrip()[:1] != b"{":
                return None
            fh.seek(0)
            doc = json.loads(fh.read().decode("utf-8"))
    except (OSError, UnicodeDecodeError, ValueError):
        return None
    return doc if isinstance(doc, dict) and doc.get("format") == MODEL_FORMAT else None


def check_not_in_a_study(out: str | os.PathLike[str], option: str) -> None:
    """Refuse an output folder that is, or lies in, a study folder (one with a study.toml),
    or that holds study folders (a studies folder): reports mixed into the data (study CLI
    review: `analyze --out <study folder>`, then `analyze --out studies` and `plan --out
    <study folder>`, ran).

    Raises
    ------
    InputError
        Naming ``option``, the folder and the study folder it would write into.
    """
    from psychodrive.errors import InputError

    try:
        target = Path(out).resolve()
    except OSError:
        return
    for q in (target, *target.parents):
        if (q / "study.toml").is_file():
            raise InputError(
                f"{option} {out}: lies in the study folder {q} (it holds a study.toml); "
                "write reports outside the study folders"
            )
    try:
        inner = next((c for c in sorted(target.iterdir()) if (c / "study.toml").is_file()), None)
    except OSError:  # missing, or not a folder: the folder checks name it
        return
    if inner is not None:
        raise InputError(
            f"{option} {out}: holds the study folder {inner} (a studies folder); write "
            "reports outside the study folders"
        )


def check_out_file(
    path: str | os.PathLike[str],
    option: str = "--out",
    inputs: tuple[str | os.PathLike[str], ...] = (),
    model: bool = False,
    model_study: str | None = None,
    expect_columns: tuple[str, ...] = (),
    command: str = "",
    forbid_columns: tuple[str, ...] = (),
    exact_columns: bool = False,
) -> None:
    """Fail before any work if ``path`` cannot be written as a file (a folder is there, or
    a file stands where one of its folders should be), or is an input of the command or a
    study's stored file (:func:`check_not_input`).

    ``expect_columns``: the command writes a table (``.csv``) or an object (``.json``) with
    these columns or keys; an existing non-empty file replaces only if it has them, i.e.
    is an earlier output of the command (``validate --out README.md`` replaced the
    repository's README, ``score --out`` a questionnaire export, README review).
    ``command`` names the command in the message. ``forbid_columns``: columns the
    command's output never has (a ``score`` output holds the metrics' columns too, and
    ``metrics --out`` replaced it, diff review). ``exact_columns``: the file has exactly
    ``expect_columns`` (a measured table with every metric plus ``subject, trial`` was
    replaced by one metrics row, quick review).

    ``model``: the command writes a model file (``fit``). It replaces only a model file
    (or an empty one); other commands never replace a model file (``score --out
    reports/s/models/objectivation.json`` turned the fitted model into a CSV, review).
    ``model_study``: the study a fit is of; a model file of another study is not replaced
    (``fit s2 --out reports/s1/models/objectivation.json`` replaced s1's model).

    Raises
    ------
    InputError
        Naming ``option`` and what is in the way.
    """
    from psychodrive.errors import InputError

    p = Path(path)
    if p.is_dir():
        raise InputError(f"{option} {p}: is a folder; expected a file name")
    if _is_special(p):
        raise InputError(f"{option} {p}: is {NOT_REGULAR}; expected a file name")
    check_out_folder(p.parent, option, shown=str(p))
    check_not_input(p, inputs, option)
    claimed = _claimed_output(p) if p.exists() else None
    if claimed is not None:
        # metrics --out DRIVEOFF_FOLDER/driveoffs.csv replaced driveoff's table with JSON
        other, sig = claimed
        where = f"its {sig}" if p.as_posix().endswith("/" + sig) else f"beside its {sig}"
        raise InputError(
            f"{option} {p}: is an output of `{other}` ({where}); writing it "
            "would replace that output (choose another file name)"
        )
    try:
        check_replaceable([p])
    except InputError as exc:
        raise InputError(f"{option}: {exc}") from None
    if p.is_file():
        doc = _model_doc(p)
        is_model = doc is not None
        if is_model and not model:
            raise InputError(
                f"{option} {p}: is an objectivation model file (of `psychodrive fit`); "
                "writing it would replace the model (choose another file name)"
            )
        if model and not is_model and p.stat().st_size > 0:
            raise InputError(
                f"{option} {p}: exists and is not a model file; a fit replaces only a "
                "model file (choose another file name)"
            )
        if expect_columns and not is_model and p.stat().st_size > 0:
            have = _first_columns(p)
            missing = [c for c in expect_columns if c not in have]
            extra = [c for c in forbid_columns if c in have]
            if exact_columns and not missing:
                extra = extra or sorted(have - set(expect_columns))
            if extra and not missing:
                raise InputError(
                    f"{option} {p}: exists and is not an output of `{command or 'this command'}` "
                    f"(it has column {extra[0]!r}); writing it would replace that file (choose "
                    "another file name, or remove it first)"
                )
            if missing:
                shown = ", ".join(repr(c) for c in missing[:3]) + (
                    ", ..." if len(missing) > 3 else ""
                )
                raise InputError(
                    f"{option} {p}: exists and is not an output of `{command or 'this command'}` "
                    f"(no column {shown}); writing it would replace that file (choose another "
                    "file name, or remove it first)"
                )
        other = doc.get("study") if doc is not None else None
        if model and model_study is not None and isinstance(other, str) and other != model_study:
            raise InputError(
                f"{option} {p}: is the model of study {other!r}; a fit of {model_study!r} "
                "would replace it (choose another file name)"
            )


def _first_columns(path: Path, limit: int = 1 << 16) -> set[str]:
    """The column names of a CSV file's header, or the keys of a JSON object (empty if it
    is neither; read from its first ``limit`` bytes for a CSV)."""
    import csv
    import json

    try:
        with open(path, "rb") as fh:
            head = fh.read(limit)
    except OSError:
        return set()
    text = head.decode("utf-8-sig", errors="replace")
    if text.lstrip().startswith("{"):
        try:
            doc = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            return set()
        return set(doc) if isinstance(doc, dict) else set()
    first = text.splitlines()[0] if text.splitlines() else ""
    return {c.strip() for c in next(csv.reader([first]), [])}


def read_only_file(path: str | os.PathLike[str]) -> Path | None:
    """The file (through symbolic links) that ``path`` would replace if it exists and its
    owner made it read-only, else ``None``. Outputs never replace a read-only file: a
    ``chmod 444 responses.csv`` was silently replaced by a writable file."""
    q = Path(os.path.realpath(path))
    if not q.is_file():
        return None
    # no write bit at all marks a read-only file even for root, whom os.access lets write
    if not (q.stat().st_mode & 0o222) or not os.access(q, os.W_OK):
        return q
    return None


def read_only_message(path: str | os.PathLike[str]) -> str:
    """The one wording of the refusal to replace a read-only file."""
    return (
        f"cannot replace {path}: the file is read-only (make it writable, e.g. chmod u+w, "
        "to let this command replace it; nothing was changed)"
    )


def check_replaceable(paths: tuple[str | os.PathLike[str], ...] | list[Any]) -> None:
    """Fail before any write if one of ``paths`` is an existing read-only file.

    Raises
    ------
    InputError
        Naming the file.
    """
    from psychodrive.errors import InputError

    for path in paths:
        q = read_only_file(path)
        if q is not None:
            raise InputError(read_only_message(path))


def written_summary(out_dir: str | os.PathLike[str], names: list[str]) -> str:
    """One line naming every file a command wrote, e.g. ``wrote out/: a.csv, b.csv,
    fig.png/.svg, traces/ (10 files)`` (a message named one file of five)."""
    top: dict[str, list[str]] = {}
    sub: dict[str, int] = {}
    for n in names:
        head, _, rest = n.partition("/")
        if rest:
            sub[head] = sub.get(head, 0) + 1
        else:
            stem, dot, ext = n.rpartition(".")
            top.setdefault(stem if dot else n, []).append(ext if dot else "")
    parts = []
    for stem, exts in top.items():
        exts = [e for e in exts if e]
        parts.append(f"{stem}.{'/.'.join(exts)}" if exts else stem)
    parts += [f"{d}/ ({k} file{'s' if k != 1 else ''})" for d, k in sub.items()]
    return f"wrote {Path(out_dir)}/: " + ", ".join(parts)


def _current_umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


_UMASK = _current_umask()


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically (temporary file + rename).

    Parameters
    ----------
    path : path-like
        Destination file; its parent folders are created.
    data : bytes
        Content.

    Returns
    -------
    pathlib.Path
        The destination path.
    """
    shown = path = Path(path)
    if read_only_file(path) is not None:  # as open(): a read-only file is not replaced
        raise PermissionError(13, "Permission denied (the file is read-only)", str(shown))
    if path.is_symlink():
        # write through the link (a responses.csv linked to a shared store was replaced by
        # a plain file, leaving the store with the old data)
        path = Path(os.path.realpath(path))
    if _is_special(path):  # a folder fails at os.replace
        raise OSError(errno.EPERM, f"{NOT_REGULAR}; not replaced", str(shown))
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    except OSError as exc:  # name the file to be written, not a temporary one
        raise _named(exc, shown) from None
    try:
        # mkstemp creates 0600 files; give the result the permissions a plain open() would
        os.fchmod(fd, 0o666 & ~_UMASK)
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException as exc:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        if isinstance(exc, OSError):
            raise _named(exc, shown) from None
        raise
    return shown


def _named(exc: OSError, path: Path) -> OSError:
    """The same kind of error, naming ``path`` (not the temporary file it failed on)."""
    if exc.errno is None:
        return exc
    return type(exc)(exc.errno, exc.strerror, str(path))


def atomic_write_text(path: str | os.PathLike[str], text: str) -> Path:
    """Write UTF-8 ``text`` to ``path`` atomically (``\\n`` line endings kept)."""
    return atomic_write_bytes(path, text.encode("utf-8"))


def csv_text(df: pd.DataFrame) -> str:
    """Deterministic CSV text of a table (no index, ``\\n`` endings, 10 significant digits)."""
    return df.to_csv(index=False, lineterminator="\n", float_format="%.10g")


def atomic_write_csv(path: str | os.PathLike[str], df: pd.DataFrame) -> Path:
    """Write a DataFrame as CSV atomically (see :func:`csv_text`)."""
    return atomic_write_text(path, csv_text(df))


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, Path):
        return str(obj)
    if isinstance(obj, pd.DataFrame):
        return [_jsonable(r) for r in obj.to_dict(orient="records")]
    if hasattr(obj, "item") and callable(obj.item) and getattr(obj, "ndim", 1) == 0:
        obj = obj.item()  # numpy scalar
    if hasattr(obj, "tolist") and not isinstance(obj, str | bytes):
        return _jsonable(obj.tolist())
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if obj is pd.NA or obj is pd.NaT:
        return None
    return obj


def json_text(obj: Any) -> str:
    """Deterministic JSON text: sorted keys, indent 2, NaN/inf written as ``null``."""
    return (
        json.dumps(_jsonable(obj), indent=2, sort_keys=True, allow_nan=False, ensure_ascii=False)
        + "\n"
    )


def atomic_write_json(path: str | os.PathLike[str], obj: Any) -> Path:
    """Write ``obj`` as JSON atomically (see :func:`json_text`)."""
    return atomic_write_text(path, json_text(obj))


@contextlib.contextmanager
def dir_lock(path: str | os.PathLike[str]) -> Iterator[None]:
    """Hold an exclusive advisory lock on the folder ``path`` itself for the block.

    Serialises concurrent writers of one study without leaving a lock file in it. Where
    a folder cannot be locked (NFS emulates ``flock`` with byte-range locks, which need a
    file open for writing), it falls back to :func:`file_lock` on ``path/.ingest.lock``.
    """
    fd = os.open(Path(path), os.O_RDONLY)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX)
        except OSError:
            os.close(fd)
            fd = -1
            with file_lock(Path(path) / ".ingest.lock"):
                yield
            return
        try:
            yield
        finally:
            fcntl.flock(fd, fcntl.LOCK_UN)
    finally:
        if fd >= 0:
            os.close(fd)


@contextlib.contextmanager
def file_lock(path: str | os.PathLike[str]) -> Iterator[None]:
    """Hold an exclusive advisory lock on ``path`` (created if absent) for the block.

    Used to serialise concurrent writers of one study (e.g. two ``ingest`` runs).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a+b") as fh:
        fcntl.flock(fh.fileno(), fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh.fileno(), fcntl.LOCK_UN)


def sha256_bytes(data: bytes) -> str:
    """Hex SHA-256 of ``data``."""
    return hashlib.sha256(data).hexdigest()


def sha256_file(path: str | os.PathLike[str]) -> str:
    """Hex SHA-256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def check_writable_folders(
    out_dir: str | os.PathLike[str], subfolders: tuple[str, ...] = ()
) -> None:
    """Fail before the first write if ``out_dir`` or one of its ``subfolders`` that exists
    is a file or cannot be written (a failed write half-way left a folder of two runs).

    Raises
    ------
    InputError
        Naming the folder and what is wrong with it.
    """
    from psychodrive.errors import InputError

    base = Path(out_dir)
    for q in (base, *(base / s for s in subfolders)):
        if q.exists() or q.is_symlink():
            if not q.is_dir():
                raise InputError(f"cannot write into {q}: it is a file, expected a folder")
            if not os.access(q, os.W_OK | os.X_OK):
                raise InputError(f"cannot write into {q}: permission denied")


#: Output folders of the commands that share file names: command → (a file only that
#: command writes there, the names it shares with others). Writing into a folder holding
#: another command's outputs replaced them (driveoff-sim driveoff into a cycle folder
#: rewrote the cycle's driveoffs.csv beside its summary.json).
OUTPUT_SIGNATURES: dict[str, tuple[str, frozenset[str]]] = {
    "driveoff-sim cycle": (
        "shifts.csv",
        frozenset({"driveoffs.csv", "summary.json", "index.html"}),
    ),
    "driveoff-sim driveoff": ("energy.csv", frozenset({"driveoffs.csv"})),
    "driveoff-sim compare": ("comparison_runs.csv", frozenset()),
    "driveoff-sim score": ("scores.csv", frozenset({"index.html"})),
    "psychodrive analyze": ("results.json", frozenset({"index.html"})),
    "psychodrive pipeline": ("summary/edt.csv", frozenset({"index.html", "summary.json"})),
}


#: Top-level names each command writes into its output folder (``*`` patterns allowed;
#: a one-file output must not replace one of them while that command's outputs are there).
OUTPUT_CLAIMS: dict[str, frozenset[str]] = {
    "driveoff-sim cycle": frozenset(
        {"summary.json", "index.html", "trace.csv", "shifts.csv", "driveoffs.csv", "*.png"}
    ),
    "driveoff-sim driveoff": frozenset(
        {"driveoffs.csv", "energy.csv", "traces", "fig_5_*_driveoffs.*"}
    ),
    "driveoff-sim compare": frozenset({"comparison*.csv", "comparison.json", "comparison.png"}),
    "driveoff-sim score": frozenset({"scores.csv", "index.html", "figures"}),
    "psychodrive analyze": frozenset({"results.json", "index.html", "tables", "figures"}),
    "psychodrive pipeline": frozenset({"summary.json", "index.html", "summary", "scoring"}),
}


def _claims(cmd: str, name: str) -> bool:
    """Whether ``cmd`` writes a top-level output called ``name``."""
    from fnmatch import fnmatchcase

    return any(fnmatchcase(name, c) for c in OUTPUT_CLAIMS.get(cmd, ()))


def present_commands(folder: str | os.PathLike[str]) -> dict[str, str]:
    """The commands whose outputs ``folder`` holds: command → its signature file.

    A candidate is a command whose signature file (:data:`OUTPUT_SIGNATURES`) is there. A
    candidate counts when another of its outputs (:data:`OUTPUT_CLAIMS`) is there that no
    other candidate writes; failing that, when one is there that no counted candidate
    writes (so two candidates that only share outputs both count: protection first). A
    ``scores.csv`` of ``psychodrive score`` in an analyze folder (whose ``index.html`` and
    ``figures/`` are analyze's, ``tables/`` its own) does not make it a score folder.
    """
    base = Path(folder)
    cand = {c: sig for c, (sig, _) in OUTPUT_SIGNATURES.items() if (base / sig).is_file()}
    if not cand:
        return {}
    names = [q.name for q in base.iterdir()]
    evidence = {
        cmd: [n for n in names if n != sig.split("/")[0] and _claims(cmd, n)]
        for cmd, sig in cand.items()
    }

    def unclaimed(cmd: str, by: Iterable[str]) -> bool:
        return any(not any(_claims(c, n) for c in by if c != cmd) for n in evidence[cmd])

    first = {c for c in cand if unclaimed(c, cand)}
    return {c: sig for c, sig in cand.items() if c in first or unclaimed(c, first)}


def _claimed_output(p: Path) -> tuple[str, str] | None:
    """``(command, its signature file)`` whose output the existing file ``p`` is, or
    ``None`` (a lone ``scores.csv`` is a re-run's own one-file output). The folder of ``p``
    and its parents are looked at: ``R/tables/validation.csv`` is inside an analyze
    folder's ``tables/``."""
    q = p.absolute()
    for depth, folder in enumerate(q.parents):
        if depth > 3:
            break
        rel = q.relative_to(folder).parts
        for cmd, sig in present_commands(folder).items():
            if rel[0] == sig.split("/")[0] or _claims(cmd, rel[0]):
                return cmd, sig
    return None


def check_foreign_outputs(out_dir: str | os.PathLike[str], command: str) -> None:
    """Fail if ``out_dir`` holds the outputs of another command whose file names
    ``command`` would overwrite (see :data:`OUTPUT_SIGNATURES`).

    Raises
    ------
    InputError
        Naming the folder, the other command and the file that would be replaced.
    """
    from psychodrive.errors import InputError

    base = Path(out_dir)
    mine = OUTPUT_SIGNATURES[command][1]
    present = present_commands(base)
    for other, (sig, shared) in OUTPUT_SIGNATURES.items():
        both = sorted(mine & shared)
        if other != command and both and other in present:
            raise InputError(
                f"--out {base}: holds the outputs of `{other}` ({sig}); `{command}` would "
                f"replace its {', '.join(both)}: choose another folder"
            )


def check_out_outputs(
    out_dir: str | os.PathLike[str],
    owned: tuple[str, ...] = (),
    inputs: tuple[str | os.PathLike[str], ...] = (),
) -> None:
    """Fail before any work if ``out_dir`` cannot be a folder, a file it will hold is a
    folder, or one is an input of the command or a study's stored file.

    Parameters
    ----------
    out_dir : path-like
        The output folder (``--out``).
    owned : tuple of str
        Relative paths of files the command writes there.
    inputs : tuple of path-like
        The command's input files (e.g. a cycle CSV named ``trace.csv`` in ``--out``).

    Raises
    ------
    PsychodriveError
        Naming the path that is in the way.
    """
    from psychodrive.errors import PsychodriveError

    p = Path(out_dir)
    check_out_folder(p, "--out")
    for n in owned:
        if (p / n).is_dir():
            raise PsychodriveError(f"cannot write {p / n}: it is a folder")
        check_not_input(p / n, inputs, "--out")


def _remove_stale_stages(out_dir: Path) -> None:
    """Remove staging folders of runs that were killed (``.stage-<pid>-*`` whose process
    is gone and that are older than 10 minutes, and those of earlier versions without a
    PID, ``.stage-xxxxxxxx``, older than a day); a live run's staging folder, and any
    other file, are left alone."""
    import re
    import shutil
    import time

    for q in out_dir.glob(".stage-*"):
        if not q.is_dir() or q.is_symlink():
            continue
        m = re.fullmatch(r"\.stage-(\d+)-.*", q.name)
        if not m:
            # the earlier format named no PID: only a day's age tells a killed run's
            try:
                old = time.time() - q.stat().st_mtime > 86400.0
            except OSError:
                continue
            if old and re.fullmatch(r"\.stage-[a-z0-9_]{8}", q.name):
                shutil.rmtree(q, ignore_errors=True)
            continue
        pid = int(m.group(1))
        if pid == os.getpid():
            continue
        try:
            # younger than 10 min: perhaps a live run of another PID namespace (container)
            if time.time() - q.stat().st_mtime < 600.0:
                continue
            os.kill(pid, 0)
        except ProcessLookupError:
            shutil.rmtree(q, ignore_errors=True)
        except (OSError, OverflowError, ValueError):  # someone else's, or not a PID
            continue


class StagedOutputs:
    """Write a command's outputs into a staging folder inside ``out_dir``, then move them in.

    Use as ``with StagedOutputs(out, owned) as stage:`` and write every output below
    ``stage`` (sub-folders allowed). The staging folder lives in ``out_dir`` itself, so the
    moves never cross file systems and need no write access to its parent. Nothing in
    ``out_dir`` changes if writing fails (folders this run created are removed again); a
    target that is a folder, or a file on the way to one, is reported before anything is
    moved; the files named in ``last`` (e.g. ``summary.json``, ``index.html``) are moved
    last, so an interrupted move leaves no summary of a mixed folder.

    Files of an earlier run that this run does not produce are removed when they are
    named in ``owned`` or their relative path (``/``-separated) fully matches one of the
    regular expressions ``owned_patterns`` (the command's own naming scheme, e.g.
    ``traces/app30_with_em.csv``); any other file, a user's included, is kept.

    Parameters
    ----------
    out_dir : path-like
        The output folder; created (with its parents) if missing.
    owned : tuple of str
        Relative paths of the files the command may write.
    owned_patterns : tuple of str
        Regular expressions of further relative paths the command may write.
    last : tuple of str
        Relative paths moved in after all others.
    keep : tuple of path-like
        Files never pruned (the command's inputs, e.g. a vehicle file named like a trace).
    """

    def __init__(
        self,
        out_dir: str | os.PathLike[str],
        owned: tuple[str, ...],
        owned_patterns: tuple[str, ...] = (),
        last: tuple[str, ...] = (),
        keep: tuple[str | os.PathLike[str], ...] = (),
    ) -> None:
        import re

        self.out_dir = Path(out_dir)
        self.owned = owned
        self.owned_patterns = tuple(re.compile(p) for p in owned_patterns)
        self.last = last
        self.keep = tuple(keep)
        #: relative paths of the files the run wrote (set when the block succeeded)
        self.written: list[str] = []

    def __enter__(self) -> Path:
        check_out_outputs(self.out_dir, self.owned)
        missing = []
        q = self.out_dir
        while not q.exists():
            missing.append(q)
            if q.parent == q:
                break
            q = q.parent
        self.created = missing  # deepest first
        try:
            self.out_dir.mkdir(parents=True, exist_ok=True)
            _remove_stale_stages(self.out_dir)
            self.stage = Path(tempfile.mkdtemp(prefix=f".stage-{os.getpid()}-", dir=self.out_dir))
        except OSError as exc:  # name the output folder, not the staging folder
            from psychodrive.errors import PsychodriveError

            self._remove_created()
            raise PsychodriveError(
                f"cannot write into {self.out_dir}: {exc.strerror or exc} (nothing was changed)"
            ) from None
        return self.stage

    def __exit__(self, exc_type, exc, tb) -> bool:
        import shutil

        from psychodrive.errors import PsychodriveError

        ok = False
        try:
            if exc_type is not None:
                # a write into the staging folder failed (disk full, ...): name the output
                # file, not the staging path it was written to
                name = getattr(exc, "filename", None)
                if isinstance(exc, OSError) and isinstance(name, str):
                    with contextlib.suppress(ValueError):
                        rel = Path(name).relative_to(self.stage)
                        raise PsychodriveError(
                            f"cannot write {self.out_dir / rel}: {exc.strerror or exc} "
                            "(nothing was changed)"
                        ) from None
                return False
            # relative paths of every staged file (sub-folders such as traces/ included)
            names = sorted(
                q.relative_to(self.stage).as_posix() for q in self.stage.rglob("*") if q.is_file()
            )
            folders = {self.out_dir}
            for n in names:
                target = self.out_dir / n
                parts = Path(n).parts
                # the file itself must not be a folder, nor a folder on its way a file
                sub = [self.out_dir.joinpath(*parts[:k]) for k in range(1, len(parts))]
                if target.is_dir() or any(d.exists() and not d.is_dir() for d in sub):
                    raise PsychodriveError(
                        f"cannot write {target}: something is in the way (nothing was changed)"
                    )
                check_replaceable([target])
                folders.update(sub)
            # every existing folder a file moves into must take it: a read-only traces/
            # failed after the top-level files had been replaced
            for d in sorted(folders):
                if d.is_dir() and not os.access(d, os.W_OK | os.X_OK):
                    raise PsychodriveError(
                        f"cannot write into {d}: permission denied (nothing was changed)"
                    )
            order = [n for n in names if n not in self.last]
            order += [n for n in self.last if n in names]
            self._move_in(order)
            produced = set(names)
            self.written = order
            for n in self.owned:
                stale = self.out_dir / n
                if n not in produced and stale.is_file() and read_only_file(stale) is None:
                    stale.unlink()
            for rx in self.owned_patterns:
                # only the sub-folder a pattern names is searched, never through a symlink
                top = rx.pattern.split("/")[0] if "/" in rx.pattern else ""
                base = self.out_dir / top
                if not base.is_dir() or base.is_symlink():
                    continue
                for q in sorted(base.rglob("*")):
                    rel = q.relative_to(self.out_dir).as_posix()
                    if (
                        q.is_file()
                        and not q.is_symlink()
                        and rel not in produced
                        and read_only_file(q) is None
                    ):
                        if rx.fullmatch(rel) and not any(
                            Path(k).exists() and os.path.samefile(q, k) for k in self.keep
                        ):
                            q.unlink()
            ok = True
            return False
        finally:
            shutil.rmtree(self.stage, ignore_errors=True)
            if not ok:
                self._remove_created()

    def _move_in(self, order: list[str]) -> None:
        """Move the staged files ``order`` to their places, in two phases.

        First every file becomes a temporary sibling of its destination (a rename, or a
        copy when the destination is on another file system: an output folder, a
        ``tables/`` or an output file that is a symbolic link onto another disk); a failure
        there removes those siblings and changes nothing. Then each sibling replaces its
        destination, a rename inside one folder, in ``order``.
        """
        import shutil

        from psychodrive.errors import PsychodriveError

        moves: list[tuple[Path, Path]] = []
        made: list[Path] = []  # sub-folders this phase creates (removed again on failure)
        current = self.out_dir
        try:
            for n in order:
                current = dest = self.out_dir / n
                if dest.is_symlink():  # as atomic_write_bytes: write through the link
                    dest = Path(os.path.realpath(dest))
                if _is_special(dest):  # a FIFO behind a link had been replaced (diff review)
                    raise PsychodriveError(
                        f"cannot write {current}: {NOT_REGULAR} (nothing was changed)"
                    )
                q = dest.parent
                new_dirs = []
                while not q.exists() and q.parent != q:
                    new_dirs.append(q)
                    q = q.parent
                dest.parent.mkdir(parents=True, exist_ok=True)
                made = new_dirs + made  # deepest first
                fd, tmp_name = tempfile.mkstemp(
                    prefix=f".{dest.name}.", suffix=".tmp", dir=dest.parent
                )
                os.close(fd)
                tmp = Path(tmp_name)
                moves.append((tmp, dest))
                try:
                    os.replace(self.stage / n, tmp)
                except OSError as exc:
                    if exc.errno != errno.EXDEV:
                        raise
                    shutil.copyfile(self.stage / n, tmp)  # onto another file system
                    with open(tmp, "rb") as fh:
                        os.fsync(fh.fileno())
                os.chmod(tmp, 0o666 & ~_UMASK)
        except BaseException as exc:  # Ctrl-C during a copy too: no temporary file stays
            for tmp, _ in moves:
                with contextlib.suppress(OSError):
                    tmp.unlink()
            for d in made:  # an empty traces/ stayed behind
                with contextlib.suppress(OSError):
                    d.rmdir()
            if not isinstance(exc, OSError):
                raise
            raise PsychodriveError(
                f"cannot write {current}: {exc.strerror or exc} (nothing was changed)"
            ) from None
        done = 0
        try:
            for tmp, dest in moves:
                os.replace(tmp, dest)  # a rename inside one folder
                done += 1
        except OSError as exc:
            for tmp, _ in moves[done:]:
                with contextlib.suppress(OSError):
                    tmp.unlink()
            replaced = ", ".join(str(d) for _, d in moves[:done]) or "none"
            raise PsychodriveError(
                f"cannot write {moves[done][1]}: {exc.strerror or exc} (already replaced: "
                f"{replaced}; re-run the command)"
            ) from None

    def _remove_created(self) -> None:
        """Remove the folders this run created, deepest first, as long as they are empty."""
        for d in self.created:
            try:
                d.rmdir()
            except OSError:
                break
