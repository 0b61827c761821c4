"""The statistics chain of thesis chapter 3 for one study, and its output files.

:func:`analyze_study` runs descriptives, Shapiro–Wilk, Mauchly, the univariate RM
ANOVA, the doubly-multivariate RM MANOVA, Bonferroni pairwise comparisons and the
EDT extraction on a :class:`~psychodrive.study.Study` and returns an
:class:`AnalysisResult`; :func:`write_analysis` writes it as
``tables/<name>.csv`` + ``results.json``; :func:`run_analyze` is the chain behind
``psychodrive analyze``.
"""

from __future__ import annotations

import dataclasses
import os
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from psychodrive import __version__, apa
from psychodrive._io import (
    atomic_write_csv,
    atomic_write_text,
    csv_text,
    json_text,
    read_only_file,
    sha256_file,
)
from psychodrive.edt import EDT_COLUMNS, edt_table
from psychodrive.errors import InputError
from psychodrive.stats import (
    ANOVA_COLUMNS,
    DESCRIPTIVES_COLUMNS,
    MANOVA_COLUMNS,
    NORMALITY_COLUMNS,
    PAIRWISE_COLUMNS,
    SPHERICITY_COLUMNS,
    descriptives,
    normality,
    pairwise_tests,
    prepare_rm,
    rm_anova,
    rm_manova,
    sphericity,
)

__all__ = [
    "AnalysisResult",
    "TABLE_NAMES",
    "TABLE_COLUMNS",
    "analyze_study",
    "write_analysis",
    "run_analyze",
    "default_out_dir",
]

#: Columns appended to ``anova``: the test the sphericity rule reports (``none``, ``gg`` or
#: ``hf``, see :func:`psychodrive.apa.sphericity_correction`), its ε-scaled df and its p.
ANOVA_REPORTED_COLUMNS = ["correction", "df1_reported", "df2_reported", "p_reported"]

#: The core tables, in file/JSON order.
TABLE_NAMES = (
    "descriptives",
    "normality",
    "sphericity",
    "anova",
    "manova",
    "pairwise",
    "edt",
)
#: Columns of each core table (the header of ``tables/<name>.csv``).
TABLE_COLUMNS = {
    "descriptives": DESCRIPTIVES_COLUMNS,
    "normality": NORMALITY_COLUMNS,
    "sphericity": SPHERICITY_COLUMNS,
    "anova": [*ANOVA_COLUMNS, *ANOVA_REPORTED_COLUMNS],
    "manova": MANOVA_COLUMNS,
    "pairwise": PAIRWISE_COLUMNS,
    "edt": EDT_COLUMNS,
}


@dataclass(frozen=True)
class AnalysisResult:
    """All statistics of one study.

    Attributes
    ----------
    study : psychodrive.study.Study
        The analysed study.
    responses : pandas.DataFrame
        Tidy responses actually used (complete subjects of a factorial study;
        all non-missing rows of a profiles study).
    n : int
        Number of subjects used.
    excluded : tuple of str
        Subjects excluded listwise (missing any cell of any criterion).
    exclusion_reasons : dict
        Excluded subject → reason.
    descriptives, normality, sphericity, anova, manova, pairwise, edt : pandas.DataFrame
        The tables (columns as in :mod:`psychodrive.stats` / :mod:`psychodrive.edt`);
        for a ``design = "profiles"`` study only ``descriptives`` has rows.
    extra : dict
        Further results added by other modules: DataFrames (e.g. ``logistic``,
        ``logistic_fit``, ``validation``) are written as ``tables/<key>.csv``; other
        values (the fitted ``model``, ``objectivation_warnings``) are kept for the
        report only.
    metadata : dict
        Study name, title, synthetic flag, design, alpha, ``n``, excluded subjects,
        package version, responses file SHA-256.
    """

    study: Any
    responses: pd.DataFrame
    n: int
    excluded: tuple[str, ...]
    exclusion_reasons: dict[str, str]
    descriptives: pd.DataFrame
    normality: pd.DataFrame
    sphericity: pd.DataFrame
    anova: pd.DataFrame
    manova: pd.DataFrame
    pairwise: pd.DataFrame
    edt: pd.DataFrame
    extra: dict[str, pd.DataFrame] = field(default_factory=dict)
    metadata: dict[str, Any] = field(default_factory=dict)

    def tables(self) -> dict[str, pd.DataFrame]:
        """Core tables then the ``extra`` DataFrames, by file name stem."""
        out = {name: getattr(self, name) for name in TABLE_NAMES}
        for key in sorted(k for k, v in self.extra.items() if isinstance(v, pd.DataFrame)):
            if key in out:
                raise ValueError(f"extra table {key!r} would overwrite a core table")
            out[key] = self.extra[key]
        return out


def _study_name_at(folder: Path) -> str | None:
    """The ``[study] name`` of the study.toml in ``folder``, ``None`` if there is none (a
    moved study whose old folder now holds another study may re-run, diff review)."""
    import tomllib

    try:
        doc = tomllib.loads((folder / "study.toml").read_text(encoding="utf-8"))
    except (OSError, ValueError, UnicodeDecodeError):
        return None
    name = doc.get("study", {}).get("name") if isinstance(doc.get("study"), dict) else None
    return name if isinstance(name, str) else None


def _check_same_study(out: Path, name: str, option: str, folder: Path | None = None) -> None:
    """Refuse an output folder holding another study's report: its ``results.json`` names
    another study (the new report replaced it and left the other study's models, plan
    and scores beside it, a mix of two studies, review), or a study of the same name in
    another folder that still holds it (a copied ``study.toml`` that kept ``[study] name``
    overwrote the bundled study's report, README review)."""
    import json

    prev = out / "results.json"
    if not prev.is_file():
        return
    try:
        meta = json.loads(prev.read_text(encoding="utf-8"))["metadata"]
        other = meta["study"]
    except (OSError, ValueError, KeyError, TypeError):
        return  # not an analyze report: the foreign-output check has spoken
    if isinstance(other, str) and other != name:
        raise InputError(
            f"{option} {out}: holds the report of study {other!r} ({prev}); analyzing "
            f"{name!r} there would mix the two studies' files: choose another folder "
            f"(default reports/{name})"
        )
    theirs = meta.get("study_folder")
    if folder is None or not isinstance(theirs, str):
        return
    here = Path(folder).resolve()
    if Path(theirs) != here and _study_name_at(Path(theirs)) == name:
        raise InputError(
            f"{option} {out}: holds the report of the study {name!r} in {theirs}; {here} "
            f"has the same [study] name, and its report would replace that one: give it a "
            "name of its own in its study.toml ([study] name) or choose another folder (--out)"
        )


#: The summary page, linked from every study report of the pipeline (one level down).
UP_LINK = ("../index.html", "↑ All studies")


def _pipeline_up_link(out: Path, name: str) -> list[tuple[str, str]]:
    """The "↑ All studies" link of a report inside a pipeline's output folder: its parent's
    ``summary.json`` lists the study (an ``analyze`` re-run after ``pipeline`` dropped the
    link from the page, README review)."""
    import json

    try:
        summary = json.loads((out.parent / "summary.json").read_text(encoding="utf-8"))
        names = {s.get("name") for s in summary.get("studies", [])}
    except (OSError, ValueError, AttributeError, TypeError):
        return []
    if name in names and (out.parent / "index.html").is_file():
        return [UP_LINK]
    return []


def with_reported_test(anova: pd.DataFrame, sphericity: pd.DataFrame, alpha: float) -> pd.DataFrame:
    """Append the reported test to an RM ANOVA table (:data:`ANOVA_REPORTED_COLUMNS`).

    Parameters
    ----------
    anova : pandas.DataFrame
        Table of :func:`psychodrive.stats.rm_anova` (columns ``ANOVA_COLUMNS``).
    sphericity : pandas.DataFrame
        Mauchly's tests of the same effects (:func:`psychodrive.stats.sphericity`).
    alpha : float
        Significance level of Mauchly's test [-].

    Returns
    -------
    pandas.DataFrame
        A copy with ``correction`` (``none``, ``gg``, ``hf``), ``df1_reported`` and
        ``df2_reported`` (the df times ε under a correction, SPSS's Greenhouse–Geisser /
        Huynh–Feldt rows) and ``p_reported``; an effect without a Mauchly row is
        reported sphericity-assumed.
    """
    out = anova.copy()
    sph = {(r.criterion, r.effect): (r.p, r.eps_gg) for r in sphericity.itertuples()}
    corr = [
        apa.sphericity_correction(*sph[key], alpha=alpha) if key in sph else "none"
        for key in zip(out["criterion"], out["effect"], strict=True)
    ]
    eps = (
        np.select(
            [np.array(corr) == "gg", np.array(corr) == "hf"],
            [out["eps_gg"].to_numpy(float), out["eps_hf"].to_numpy(float)],
            1.0,
        )
        if len(out)
        else np.ones(0)
    )
    eps = np.where(np.isfinite(eps), eps, 1.0)
    p_col = {"none": "p", "gg": "p_gg", "hf": "p_hf"}
    out["correction"] = corr
    out["df1_reported"] = out["df1"].to_numpy(float) * eps
    out["df2_reported"] = out["df2"].to_numpy(float) * eps
    out["p_reported"] = [out[p_col[c]].iloc[i] for i, c in enumerate(corr)]
    return out


def _empty(name: str) -> pd.DataFrame:
    return pd.DataFrame({c: pd.Series(dtype=object) for c in TABLE_COLUMNS[name]})


def _missing_cells(used: pd.DataFrame, study: Any) -> dict[str, str]:
    """Subjects of ``used`` (rated rows) that lack ratings of some design cells.

    Returns
    -------
    dict
        Subject ID → which profiles lack which criteria, e.g. ``"profile 1: all criteria;
        profile 2: comfort"``, in natural subject order.
    """
    from psychodrive.study import absent_cells

    crits = list(study.criterion_names)
    out: dict[str, str] = {}
    for subj, absent in absent_cells(used, study).items():
        cells = set(absent)
        parts = []
        for pid in study.profile_ids:
            miss = [c for c in crits if (pid, c) in cells]
            if miss:
                what = "all criteria" if len(miss) == len(crits) else ", ".join(miss)
                parts.append(f"profile {pid}: {what}")
        out[subj] = "no rating of " + "; ".join(parts)
    return out


def analyze_study(study: Any) -> AnalysisResult:
    """Run the chapter-3 statistics chain on a study.

    Parameters
    ----------
    study : psychodrive.study.Study
        From :func:`psychodrive.study.load_study`. ``design = "factorial"`` needs
        exactly two factors; ``design = "profiles"`` gets descriptives only.

    Returns
    -------
    AnalysisResult

    Raises
    ------
    InputError
        No responses, or too few complete subjects for the RM statistics.
    """
    responses = study.load_responses()
    stale = list(responses.attrs.get("stale_levels", []))
    if len(responses) == 0:
        raise InputError(f"{study.responses_path}: no responses (run `psychodrive ingest` first)")
    criteria = tuple(study.criterion_names)
    warn_msgs: list[str] = []
    if study.design != "factorial":
        used = responses[responses["rating"].notna()].reset_index(drop=True)
        desc = descriptives(used, criteria=criteria)
        n = int(used["subject"].nunique())
        excluded: tuple[str, ...] = ()
        reasons: dict[str, str] = {}
        incomplete = _missing_cells(used, study)
        tabs = {name: _empty(name) for name in TABLE_NAMES if name != "descriptives"}
        tabs["descriptives"] = desc
    else:
        if len(study.factors) != 2:
            raise InputError(
                f"{study.path / 'study.toml'}: the RM analysis needs exactly two factors, "
                f"found {len(study.factors)}"
            )
        fa, fb = study.factors
        try:
            rm = prepare_rm(
                responses,
                dv="rating",
                within=(fa.name, fb.name),
                subject="subject",
                criterion="criterion",
                levels={fa.name: tuple(fa.levels), fb.name: tuple(fb.levels)},
                criteria=criteria,
            )
        except InputError as exc:  # name the file (rows: the canonical sorted table)
            raise InputError(f"{study.responses_path}: {exc}") from None
        keep = set(rm.subjects)
        used = responses[responses["subject"].isin(keep)].reset_index(drop=True)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            norm = normality(used, criteria=criteria)
        warn_msgs = [str(w.message) for w in caught]
        pw = pairwise_tests(rm, alpha=study.alpha)
        tabs = {
            "descriptives": descriptives(used, criteria=criteria),
            "normality": norm,
            "sphericity": sphericity(rm),
            "anova": rm_anova(rm),
            "manova": rm_manova(rm),
            "pairwise": pw,
            "edt": edt_table(pw, alpha=study.alpha),
        }
        tabs["anova"] = with_reported_test(tabs["anova"], tabs["sphericity"], study.alpha)
        n, excluded, reasons = rm.n, rm.excluded, dict(rm.exclusion_reasons)
        incomplete = {}  # listwise: incomplete subjects are the excluded ones
        for row in tabs["anova"].itertuples():
            if row.F != row.F:  # NaN: the effect's error sum of squares is 0
                warn_msgs.append(
                    f"RM ANOVA undefined for criterion {row.criterion!r}, effect {row.effect}: "
                    "every subject rated the same pattern over its levels (error sum of "
                    "squares 0); F, p and epsilon = NaN"
                )
        undefined = tabs["pairwise"][tabs["pairwise"]["t"].isna()]
        if n >= 2 and len(undefined):
            # the two-level ANOVA's F and the pairwise t are one test: both undefined
            pairs = [
                f"{r.criterion!r}, {r.factor} {r.level_a:g} vs {r.level_b:g}"
                for r in undefined.itertuples()
            ]
            warn_msgs.append(
                f"pairwise comparison undefined for {len(pairs)} pair(s) ({'; '.join(pairs[:5])}"
                + (", …" if len(pairs) > 5 else "")
                + "): every subject's difference is the same (standard error 0); t and p = NaN, "
                "not significant for the EDTs"
            )
        # too few subjects for the effect's contrasts: the covariance is rank deficient
        # and Mauchly's W is 0 by construction (it was a silent blank p; stats review)
        short: dict[str, list[str]] = {}
        q_of = {(r.criterion, r.effect): int(r.df1) for r in tabs["anova"].itertuples()}
        for row in tabs["sphericity"].itertuples():
            q = q_of.get((row.criterion, row.effect), 0)
            if q >= 2 and n - 1 < q:
                short.setdefault(str(row.effect), []).append(str(row.criterion))
        for effect, crits in short.items():
            q = next(v for (c, e), v in q_of.items() if e == effect)
            warn_msgs.append(
                f"Mauchly's test undefined for effect {effect} (criteria {', '.join(crits)}): "
                f"{n} subjects give {n - 1} error df for its {q} contrasts (needs at least "
                f"{q + 1} subjects); W = 0 by construction and its p is blank, and the "
                "Greenhouse-Geisser/Huynh-Feldt epsilon come from a rank-deficient covariance; "
                "the ANOVA reports the Greenhouse-Geisser test (sphericity untestable)"
            )
    for t in tabs.values():
        t.attrs.clear()
    metadata = {
        "study": study.name,
        "title": study.title,
        "synthetic": bool(study.synthetic),
        "design": study.design,
        "alpha": float(study.alpha),
        "factors": [
            {"name": f.name, "unit": f.unit, "levels": list(f.levels)} for f in study.factors
        ],
        "criteria": list(criteria),
        "n": int(n),
        "excluded": list(excluded),
        "exclusion_reasons": reasons,
        # profiles designs use every rating: subjects lacking some are kept, named here
        "incomplete_subjects": incomplete,
        "warnings": [*stale, *warn_msgs],
        "psychodrive_version": __version__,
        "responses_sha256": sha256_file(study.responses_path),
        # the study folder (a copy of a study.toml that keeps its [study] name is another
        # study with the same name: its report must not silently replace this one's)
        "study_folder": str(Path(study.path).resolve()),
    }
    return AnalysisResult(
        study=study,
        responses=used,
        n=int(n),
        excluded=tuple(excluded),
        exclusion_reasons=reasons,
        extra={},
        metadata=metadata,
        **tabs,
    )


def write_analysis(result: AnalysisResult, out_dir: str | os.PathLike[str]) -> list[Path]:
    """Write ``tables/*.csv`` and ``results.json`` (all content rendered first).

    Parameters
    ----------
    result : AnalysisResult
    out_dir : path-like
        Output folder (created).

    Returns
    -------
    list of pathlib.Path
        The files written.
    """
    out_dir = Path(out_dir)
    tables = result.tables()
    contents: dict[Path, str] = {
        out_dir / "tables" / f"{name}.csv": csv_text(df) for name, df in tables.items()
    }
    payload = {"metadata": result.metadata, "tables": {k: v for k, v in tables.items()}}
    contents[out_dir / "results.json"] = json_text(payload)
    written = []
    for path, text in contents.items():
        written.append(atomic_write_text(path, text))
    return written


def default_out_dir(study: Any) -> Path:
    """``reports/<study name>/`` relative to the current directory."""
    return Path("reports") / study.name


def run_analyze(
    study_dir: str | os.PathLike[str],
    out_dir: str | os.PathLike[str] | None = None,
    *,
    fit: Any = None,
    option: str | None = None,
    links: list[tuple[str, str]] | None = None,
) -> AnalysisResult:
    """Load a study, analyse it and write its tables (``psychodrive analyze``).

    Parameters
    ----------
    study_dir : path-like
        Study folder (or its ``study.toml``).
    out_dir : path-like, optional
        Output folder; default ``reports/<study name>/``.
    fit : psychodrive.objectivation.FitResult, optional
        The study's objectivation fit when already computed (the pipeline's);
        by default it is fitted here.
    option : str, optional
        How the output folder is named in an error (the CLI passes ``"--out"``).
    links : list of (str, str), optional
        ``(href, label)`` of pages above the report (the pipeline's summary page).

    Returns
    -------
    AnalysisResult
        Including any tables added by the hooks below.
    """
    from psychodrive._io import (
        StagedOutputs,
        check_foreign_outputs,
        check_not_in_a_study,
        check_out_folder,
        check_replaceable,
        check_writable_folders,
    )
    from psychodrive.study import load_study

    study = load_study(study_dir)
    out = Path(out_dir) if out_dir is not None else default_out_dir(study)
    check_out_folder(out, option or "output folder")
    check_not_in_a_study(out, option or "output folder")
    check_foreign_outputs(out, "psychodrive analyze")
    _check_same_study(out, study.name, option or "output folder", study.path)
    # a figures/ that is a file (or read-only) failed after tables/ and results.json had
    # been replaced: every folder is checked before any work
    check_writable_folders(out, ("tables", "figures"))
    result = analyze_study(study)

    # --- hooks: other modules add to the result here, before anything is written ---
    # objectivation (issue 4): tables/logistic.csv, logistic_fit.csv (+ validation.csv
    # when the study names a validation study), the fitted model and the fit warnings
    # (also in results.json metadata) for studies with predictors
    if study.predictors:
        from psychodrive.objectivation import analysis_extras

        extras = analysis_extras(study, fit=fit)
        meta = dict(result.metadata)
        meta["warnings"] = [*meta["warnings"], *extras.get("objectivation_warnings", [])]
        result = dataclasses.replace(result, extra={**result.extra, **extras}, metadata=meta)

    # --- hooks: outputs built from the result (e.g. the HTML report); built in memory
    # before anything is written, so a failing step leaves no partial output ---
    # report (issue 6): DIR/index.html + DIR/figures/*.svg|png
    from psychodrive.report import build_analysis_report, write_report

    report, report_tables = build_analysis_report(result, study, out)
    if links is None:
        links = _pipeline_up_link(out, study.name)
    report.links = list(links)

    # every file this run writes is recorded in results.json (metadata.outputs), so that
    # a later run removes exactly the ones of an earlier run it no longer writes
    outputs = sorted(
        {f"tables/{n}.csv" for n in [*result.tables(), *report_tables]}
        | {f"figures/{f.name}.{ext}" for f in report.figures for ext in ("svg", "png")}
        | {"results.json", "index.html"}
    )
    previous = _recorded_outputs(out)
    # a read-only output is refused before the first write (only the files written here
    # count: a read-only model file or a user's file beside them is not replaced)
    check_replaceable([out / o for o in outputs])
    result = dataclasses.replace(result, metadata={**result.metadata, "outputs": outputs})
    # everything is written into a staging folder inside ``out`` and moved in at the end
    # (results.json and index.html last): a run that fails or is killed while writing
    # leaves the earlier analysis as it was, not a mix of two runs
    with StagedOutputs(out, tuple(outputs), last=("results.json", "index.html")) as stage:
        write_analysis(result, stage)
        for name, table in report_tables.items():
            atomic_write_csv(stage / "tables" / f"{name}.csv", table)
        write_report(report, stage)
    _prune_stale(out, previous, set(outputs))

    return result


def _recorded_outputs(out: Path) -> list[str]:
    """The outputs an earlier analysis recorded in ``out/results.json`` (none if absent)."""
    import json

    try:
        meta = json.loads((out / "results.json").read_text(encoding="utf-8"))["metadata"]
        rec = meta.get("outputs", [])
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return []
    return [r for r in rec if isinstance(r, str)] if isinstance(rec, list) else []


def _prune_stale(out: Path, previous: list[str], current: set[str]) -> None:
    """Remove the tables and figures an earlier analysis recorded writing into ``out`` that
    this one does not write (e.g. ``logistic.csv`` once the models can no longer be
    fitted), so that the folder never mixes two runs; files the analysis did not write
    (a user's own CSV or figure), symbolic links and anything outside ``tables/`` and
    ``figures/`` are left alone."""
    for rel in previous:
        parts = Path(rel).parts
        if rel in current or len(parts) != 2 or parts[0] not in ("tables", "figures"):
            continue
        q = out / rel
        if (
            q.is_file()
            and not q.is_symlink()
            and not q.parent.is_symlink()
            and read_only_file(q) is None  # a read-only file is kept, as by StagedOutputs
        ):
            q.unlink()
