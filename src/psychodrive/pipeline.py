"""The one-command pipeline: every study → tables, models, reports → ``reports/index.html``.

:func:`run_pipeline` runs, for every study folder under ``studies/`` (sorted by
name):

1. **fit** (studies with ``[objectivation] predictors``):
   the objectivation models, written to ``<out>/<study>/models/objectivation.json``;
2. **analyze**: :func:`psychodrive.analysis.run_analyze` — the chapter-3
   statistics, the logistic and validation tables and the study report
   (``<out>/<study>/index.html`` + ``figures/``), which shows the model file of
   step 1;

then **score** (once the simulator's scoring has landed, see
:func:`_simulator_scoring`): the simulated drive-offs scored with the fitted
study-1 model and with the built-in published model side by side; and finally
the **summary**: ``<out>/index.html`` linking every report and summarising the
key results, plus ``<out>/summary/*.csv`` and ``<out>/summary.json``.

A failing study is reported and the others still run; :class:`PipelineResult`
lists the failures and the CLI exits non-zero at the end. Outputs are
deterministic (sorted studies, seeded/closed-form computations, no timestamps
in tables, JSON or HTML); wall times are only printed.
"""

from __future__ import annotations

import contextlib
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd
from markupsafe import Markup, escape

from psychodrive import __version__, apa
from psychodrive._io import atomic_write_csv, atomic_write_json
from psychodrive.errors import PsychodriveError

__all__ = [
    "StepRecord",
    "StudyOutcome",
    "PipelineResult",
    "run_pipeline",
    "plan_steps",
]


@dataclass
class StepRecord:
    """One executed step: what, for which study, whether it worked, how long it took [s]."""

    study: str
    step: str
    ok: bool
    message: str = ""
    seconds: float = 0.0


@dataclass
class StudyOutcome:
    """What the pipeline produced for one study.

    Attributes
    ----------
    name, title : str
        Study name (folder) and title.
    out_dir : pathlib.Path
        The study's report folder.
    ok : bool
        Every step of the study succeeded.
    error : str or None
        The first failure, one line.
    result : AnalysisResult or None
        The :class:`~psychodrive.analysis.AnalysisResult` of the analyze step.
    model_path : pathlib.Path or None
        Model file written by the fit step.
    """

    name: str
    title: str
    out_dir: Path
    ok: bool = True
    error: str | None = None
    result: Any = None
    model_path: Path | None = None

    @property
    def study(self) -> Any:
        """The analysed :class:`~psychodrive.study.Study` (``None`` before the analyze step)."""
        return None if self.result is None else self.result.study


@dataclass
class PipelineResult:
    """Outcome of :func:`run_pipeline`."""

    out_dir: Path
    studies: list[StudyOutcome]
    steps: list[StepRecord] = field(default_factory=list)
    scoring: dict[str, Any] = field(default_factory=dict)
    index_path: Path | None = None

    @property
    def failures(self) -> list[StepRecord]:
        """The failed steps."""
        return [s for s in self.steps if not s.ok]

    @property
    def ok(self) -> bool:
        """No step failed."""
        return not self.failures


def _one_line(exc: BaseException) -> str:
    if isinstance(exc, PsychodriveError):
        return str(exc)
    return f"{type(exc).__name__}: {exc}"


def plan_steps(study_dirs: list[Path]) -> list[tuple[Path, str]]:
    """The (study folder, step) pairs the pipeline will run, in order.

    Studies whose ``study.toml`` cannot be read still get an ``analyze`` step (it
    fails and is reported).
    """
    from psychodrive.study import load_study

    plan = []
    for d in study_dirs:
        try:
            st = load_study(d)
            if st.predictors:
                plan.append((d, "fit"))
        except PsychodriveError:
            pass
        plan.append((d, "analyze"))
    return plan


#: Folders of ``--out`` the pipeline writes itself (a study of that name would share them).
#: Study names the pipeline's own outputs use: its folders, and the published model's
#: scoring label (a study named "published" shared scoring/published with it).
_RESERVED_NAMES = frozenset({"summary", "scoring", "published"})


def _refuse_duplicate_names(study_dirs: list[Path]) -> None:
    """Two study folders with the same ``[study] name`` would write one output folder
    (a copied study whose name was not changed: both analyses ran into it at once)."""
    from psychodrive.study import load_study

    seen: dict[str, Path] = {}
    for d in study_dirs:
        try:
            name = load_study(d).name
        except PsychodriveError:
            continue  # reported by its analyze step
        if name in _RESERVED_NAMES:
            raise PsychodriveError(
                f"{d / 'study.toml'}: the study name {name!r} ([study] name) is used by the "
                f"pipeline's own outputs ({', '.join(sorted(_RESERVED_NAMES))}: its folders and "
                "the published model's scoring); rename the study"
            )
        if name in seen:
            raise PsychodriveError(
                f"{seen[name] / 'study.toml'} and {d / 'study.toml'}: both name the study "
                f"{name!r} ([study] name), so their reports would share one folder; "
                "give each study its own name"
            )
        seen[name] = d


def _simulator_scoring() -> Callable[..., Any] | None:
    """The simulator's drive-off scoring (issue 9), if installed; ``None`` otherwise.

    ``driveoff_sim.score.score_driveoffs(model, out_dir) -> DataFrame`` simulates the
    APP sweep with and without EM, scores it with ``model`` and writes
    ``out_dir/scores.csv`` and ``out_dir/index.html``.
    """
    try:
        from driveoff_sim.score import score_driveoffs
    except ImportError:
        return None
    return score_driveoffs


#: Study predictors the simulator computes as drive-off metrics (models with only
#: these predictors can score simulated drive-offs).
SIMULATED_PREDICTORS = frozenset(
    {"mean_jerk", "max_acceleration", "response_time", "engine_speed_flare", "engine_speed_plateau"}
)


def run_pipeline(
    studies_dir: str | Path = "studies",
    out_dir: str | Path = "reports",
    *,
    progress: bool = True,
    console: Any = None,
    jobs: int | None = None,
    scoring: bool = True,
) -> PipelineResult:
    """Analyse every study, fit and validate the models, score, write the summary page.

    Parameters
    ----------
    studies_dir : path-like
        Folder whose sub-folders hold ``study.toml`` files.
    out_dir : path-like
        Output root; each study gets ``<out_dir>/<study name>/``.
    progress : bool
        Show a rich progress bar (on ``console``).
    console : rich.console.Console, optional
        Where progress and failures are printed.
    jobs : int, optional
        Studies analysed in parallel worker processes (default: one per core, at
        most 2). Outputs do not depend on it.
    scoring : bool
        Run the simulator scoring step (``False``: skipped and said so on the page).

    Returns
    -------
    PipelineResult

    Raises
    ------
    PsychodriveError
        When ``studies_dir`` does not exist or holds no study.
    """
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from psychodrive.study import find_studies

    console = console or Console(stderr=True)
    studies_dir = Path(studies_dir)
    out = Path(out_dir)
    if not studies_dir.is_dir():
        what = "is a file, not a folder" if studies_dir.exists() else "does not exist"
        raise PsychodriveError(
            f"studies folder {studies_dir} {what}; give the folder of your study folders "
            "with --studies DIR (the default 'studies' is relative to where you run it)"
        )
    dirs = find_studies(studies_dir)
    if not dirs:
        raise PsychodriveError(
            f"{studies_dir}: no study folders (sub-folders with a study.toml) found"
        )
    _refuse_duplicate_names(dirs)
    plan = plan_steps(dirs)
    total = len(plan) + 2  # + scoring + summary
    res = PipelineResult(out, [])
    steps_of: dict[Path, list[str]] = {}
    for d, step in plan:
        steps_of.setdefault(d, []).append(step)

    prog = Progress(
        TextColumn("[bold blue]{task.description:<44}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        console=console,
        disable=not progress,
        transient=False,
    )

    from rich.markup import escape as rich_escape

    def report_failures(records: list[StepRecord], details: list[str]) -> None:
        for rec, detail in zip(records, details, strict=True):
            if not rec.ok:
                console.print(
                    f"[bold red]✗ {rich_escape(rec.study)} {rec.step}:[/] {rich_escape(rec.message)}",
                    highlight=False,
                )
                if detail:
                    console.print(rich_escape(detail), style="dim", highlight=False)

    def keep(result: tuple[Any, StepRecord, str]) -> Any:
        # the (value, record, detail) of a step, run here or by a worker
        value, rec, detail = result
        res.steps.append(rec)
        report_failures([rec], [detail])
        return value

    def record(study: str, step: str, fn: Callable[[], Any]) -> Any:
        return keep(_timed(study, step, fn))

    jobs = _jobs(jobs, len(dirs))
    with prog:
        task = prog.add_task("pipeline", total=total)
        done: dict[Path, tuple[StudyOutcome, list[StepRecord], list[str]]] = {}
        scored: dict[str, tuple[Any, StepRecord, str]] = {}  # scoring done in the pool
        if jobs == 1:
            for d in dirs:
                prog.update(task, description=f"{d.name}: {' + '.join(steps_of[d])}")
                done[d] = _run_study(d, out, steps_of[d])
                res.steps.extend(done[d][1])
                report_failures(done[d][1], done[d][2])
                prog.advance(task, len(steps_of[d]))
        else:
            import multiprocessing as mp
            from concurrent.futures import ProcessPoolExecutor, as_completed

            _preload()  # import the heavy modules once, before forking the workers

            prog.update(task, description=f"{len(dirs)} studies on {jobs} processes")
            ctx = mp.get_context("fork")
            with ProcessPoolExecutor(max_workers=jobs, mp_context=ctx) as pool:
                # longest first (fewer idle workers at the end); results are kept in name order
                futures: dict[Any, Any] = {
                    pool.submit(_run_study, d, out, steps_of[d]): d
                    for d in sorted(dirs, key=_cost, reverse=True)
                }
                # the scoring runs in the pool too, each model as soon as it exists (run
                # after the pool it kept one core idle for ~7 s, a third of the run; speed
                # review); the records are put back in order by _scoring_step
                score_ok = scoring and _simulator_scoring() is not None

                def submit_scoring(label: str, model: Any) -> None:
                    # a pool broken by a dead worker refuses new tasks: that scoring then
                    # runs in this process after the pool, as a crashed one does (a raise
                    # here had aborted the run; diff review)
                    with contextlib.suppress(Exception):
                        futures[pool.submit(_score_model, label, model, out)] = label

                if score_ok:
                    submit_scoring("published", "published")
                while futures:
                    fut = next(as_completed(futures))
                    d = futures.pop(fut)
                    if isinstance(d, str):  # a scoring task
                        # its worker died (the step's own errors come back as records):
                        # left to run in this process after the pool
                        with contextlib.suppress(Exception):
                            scored[d] = fut.result()
                        continue
                    try:
                        done[d] = fut.result()
                    except Exception as exc:  # worker crashed: report it like a failed step
                        oc = StudyOutcome(d.name, d.name, out / d.name, False, _one_line(exc))
                        done[d] = (oc, [StepRecord(d.name, "analyze", False, _one_line(exc))], [""])
                    report_failures(done[d][1], done[d][2])
                    prog.update(task, description=f"{d.name}: done")
                    prog.advance(task, len(steps_of[d]))
                    model, _ = _scored_model(done[d][0])
                    if score_ok and model is not None:
                        submit_scoring(done[d][0].name, model)
            for d in dirs:  # deterministic order of the records
                res.steps.extend(done[d][1])
        res.studies = [done[d][0] for d in dirs]

        prog.update(task, description="simulated drive-offs: score")
        if scoring:
            res.scoring = _scoring_step(res, out, keep, scored)
        else:
            res.scoring = {"status": "skipped", "message": "scoring skipped (--skip-scoring)"}
        prog.advance(task)

        prog.update(task, description="summary: reports/index.html")
        value = record("pipeline", "summary", lambda: _write_summary(res, out))
        if not isinstance(value, Exception):
            res.index_path = value
        prog.advance(task)
        prog.update(task, description="done" if res.ok else f"done, {len(res.failures)} failure(s)")
    return res


def _preload() -> None:
    """Import what every study step needs (matplotlib/seaborn, statsmodels, the chain)."""
    # the two statsmodels modules the fits use (statsmodels.api costs ~0.3 s more; speed
    # review)
    import statsmodels.discrete.discrete_model  # noqa: F401
    import statsmodels.miscmodels.ordinal_model  # noqa: F401

    import psychodrive.analysis  # noqa: F401
    import psychodrive.figures  # noqa: F401
    import psychodrive.objectivation  # noqa: F401
    import psychodrive.regions  # noqa: F401
    import psychodrive.report  # noqa: F401
    import psychodrive.validation  # noqa: F401

    psychodrive.figures.apply_style()
    psychodrive.report.template_env().get_template("report.html.j2")


def _cost(study_dir: Path) -> int:
    """Rough cost of a study (figures to draw) for scheduling the workers."""
    from psychodrive.study import load_study

    try:
        st = load_study(study_dir)
    except PsychodriveError:
        return 0
    cost = len(st.criteria)
    if st.design == "factorial":
        cost += len(st.factors) + 1
    if st.predictors:
        cost += 3 + (1 if st.validation else 0)
    return cost


def _jobs(jobs: int | None, n_studies: int) -> int:
    """Worker processes: ``jobs`` if given, else one per core (at most 2), never more than studies."""
    import os

    if jobs is None:
        jobs = min(2, os.cpu_count() or 1)
    if jobs < 1:
        raise PsychodriveError(f"--jobs: expected a positive number of processes, got {jobs}")
    return max(1, min(jobs, n_studies))


def _timed(study: str, step: str, fn: Callable[[], Any]) -> tuple[Any, StepRecord, str]:
    """Run one step; a failure is returned (as the exception) and recorded, never raised."""
    t0 = time.perf_counter()
    try:
        value = fn()
    except Exception as exc:  # a failing study must not stop the others
        detail = "" if isinstance(exc, PsychodriveError) else traceback.format_exc(limit=6)
        return exc, StepRecord(study, step, False, _one_line(exc), time.perf_counter() - t0), detail
    return value, StepRecord(study, step, True, "", time.perf_counter() - t0), ""


def _run_study(
    d: Path, out: Path, steps: list[str]
) -> tuple[StudyOutcome, list[StepRecord], list[str]]:
    """All steps of one study (runs in a worker process when ``jobs > 1``)."""
    from psychodrive.study import load_study

    oc = StudyOutcome(d.name, d.name, out / d.name)
    records: list[StepRecord] = []
    details: list[str] = []
    fit = None  # fitted once: saved as the model file, then reused by the analyze step
    for step in steps:
        # a failed fit still gets the study's RM report, as `analyze` writes it (the
        # pipeline wrote no reports/<study>/ at all; study CLI review); the study stays failed
        if not oc.ok and not (step == "analyze" and records and records[-1].step == "fit"):
            break
        if step == "fit":
            value, rec, detail = _timed(d.name, "fit", lambda: _fit_step(load_study(d), out))
            if rec.ok:
                oc.model_path, fit = value
        else:
            value, rec, detail = _timed(
                d.name, "analyze", lambda fit=fit: _analyze_step(d, out, fit)
            )
            if rec.ok:
                oc.result = value
                oc.name, oc.title = value.study.name, value.study.title
                oc.out_dir = out / value.study.name
        records.append(rec)
        details.append(detail)
        if not rec.ok and oc.ok:
            oc.ok, oc.error = False, rec.message
    return oc, records, details


def _fit_step(study: Any, out: Path) -> tuple[Path, Any]:
    """Fit the study's models; save them where its report goes (``<out>/<study name>/``)."""
    from psychodrive.models import save_model
    from psychodrive.objectivation import fit_study

    fit = fit_study(study)
    return save_model(fit.model, out / study.name / "models" / "objectivation.json"), fit


def _analyze_step(study_dir: Path, out: Path, fit: Any = None) -> Any:
    from psychodrive.analysis import UP_LINK, run_analyze
    from psychodrive.study import load_study

    study = load_study(study_dir)
    return run_analyze(study_dir, out / study.name, fit=fit, links=[UP_LINK])


def _scored_model(oc: StudyOutcome) -> tuple[Path | None, str]:
    """The model file of a study to score simulated drive-offs with, or why there is none
    (``""``: the study has no model, e.g. a failed fit or no objectivation)."""
    if not (oc.ok and oc.model_path is not None and oc.study is not None):
        return None, ""
    if set(oc.study.predictors) <= SIMULATED_PREDICTORS:
        return oc.model_path, ""
    # said, not silently left out (README review: a study whose factor was renamed had
    # only scoring/published and no word why)
    other = sorted(set(oc.study.predictors) - SIMULATED_PREDICTORS)
    return None, (
        f"its model's predictor(s) {', '.join(other)} are not drive-off metrics "
        f"of the simulator ({', '.join(sorted(SIMULATED_PREDICTORS))})"
    )


def _score_model(label: str, model: Any, out: Path) -> tuple[Any, StepRecord, str]:
    """Score the simulated drive-offs with one model (a worker task when ``jobs > 1``)."""
    score = _simulator_scoring()
    dest = out / "scoring" / label
    links = [("../../index.html", "↑ All studies")]
    if label != "published":
        links.append((f"../../{label}/index.html", f"Study report ({label})"))
    return _timed(f"scoring:{label}", "score", lambda: score(model, dest, links=links))


def _scoring_step(
    res: PipelineResult,
    out: Path,
    keep: Callable[[tuple[Any, StepRecord, str]], Any],
    done: dict[str, tuple[Any, StepRecord, str]] | None = None,
) -> dict[str, Any]:
    """Score the simulated drive-offs with the fitted and the published model (issue 9).

    ``keep`` records a :func:`_score_model` result and returns its value. ``done``: label →
    results already computed (by the worker pool, overlapping the studies); the others are
    computed here. Records are kept in model order either way.
    """
    if _simulator_scoring() is None:
        return {
            "status": "unavailable",
            "message": "the simulator's drive-off scoring is not installed",
        }
    runs: dict[str, Any] = {}
    models: list[tuple[str, Any]] = [("published", "published")]
    not_scored: dict[str, str] = {}
    for oc in res.studies:
        model, why = _scored_model(oc)
        if model is not None:
            models.append((oc.name, model))
        elif why:
            not_scored[oc.name] = why
    for label, model in models:
        dest = out / "scoring" / label
        result = (done or {}).get(label)
        value = keep(result if result is not None else _score_model(label, model, out))
        if isinstance(value, Exception):
            runs[label] = {"ok": False, "error": _one_line(value), "dir": dest}
        else:
            runs[label] = {"ok": True, "table": value, "dir": dest, "model": str(model)}
    return {"status": "done", "runs": runs, "not_scored": not_scored}


# ------------------------------------------------------------------ summary


def _summary_tables(res: PipelineResult) -> dict[str, pd.DataFrame]:
    """Cross-study tables (deterministic: studies sorted by name, rows in result order)."""
    edt, wilks, models, anova = [], [], [], []
    for oc in sorted(res.studies, key=lambda o: o.name):
        r = oc.result
        if r is None:
            continue
        if len(r.edt):
            e = r.edt.copy()
            e.insert(0, "study", oc.name)
            e.insert(2, "unit", [oc.study.unit_of(f) for f in e["factor"]])
            edt.append(e)
        if len(r.manova):
            w = r.manova[r.manova["statistic"] == "wilks"].copy()
            w.insert(0, "study", oc.name)
            wilks.append(w)
        if len(r.anova):
            a = r.anova.copy()
            a.insert(0, "study", oc.name)
            anova.append(a)
        coefs = r.extra.get("logistic")
        if coefs is not None and len(coefs):
            c = coefs.copy()
            c.insert(0, "study", oc.name)
            models.append(c)
    out = {}
    if edt:
        out["edt"] = pd.concat(edt, ignore_index=True)
    if wilks:
        out["manova_wilks"] = pd.concat(wilks, ignore_index=True)
    if anova:
        out["anova"] = pd.concat(anova, ignore_index=True)
    if models:
        out["logistic"] = pd.concat(models, ignore_index=True)
    return out


#: The tables of ``summary/`` (``<name>.csv``), written when at least one study has rows.
SUMMARY_TABLES = ("edt", "manova_wilks", "anova", "logistic")


def _write_summary(res: PipelineResult, out: Path) -> Path:
    from psychodrive._io import StagedOutputs, check_replaceable
    from psychodrive.report import write_report

    tables = _summary_tables(res)
    rep = _index_report(res, out, tables)
    # a read-only index.html failed (a traceback) after summary.json and summary/ had been
    # replaced: every file of the summary is checked first
    written = (
        [f"summary/{n}.csv" for n in tables]
        + ["summary.json", "index.html"]
        + [f"figures/{f.name}.{e}" for f in rep.figures for e in ("svg", "png")]
    )
    check_replaceable([out / o for o in written])
    # every summary table the pipeline can write is its own: one an earlier run wrote and
    # this one does not (no study with models now) is removed with the move
    owned = sorted({*written, *(f"summary/{n}.csv" for n in SUMMARY_TABLES)})
    summary = _summary_json(res, out, tables)
    # staged and moved in at the end (the page last): a failed write keeps the earlier
    # summary whole
    with StagedOutputs(out, tuple(owned), last=("summary.json", "index.html")) as stage:
        for name, df in tables.items():
            atomic_write_csv(stage / "summary" / f"{name}.csv", df)
        atomic_write_json(stage / "summary.json", summary)
        write_report(rep, stage)
    return out / "index.html"


def _summary_json(res: PipelineResult, out: Path, tables: dict[str, pd.DataFrame]) -> dict:
    """The content of the pipeline's ``summary.json``."""
    return {
        "psychodrive_version": __version__,
        "studies": [
            {
                "name": oc.name,
                "title": oc.title,
                "ok": oc.ok,
                "error": oc.error,
                "report": f"{oc.name}/index.html" if oc.result is not None else None,
                "model": (
                    oc.model_path.relative_to(out).as_posix() if oc.model_path is not None else None
                ),
                "n": None if oc.result is None else int(oc.result.n),
                "excluded": [] if oc.result is None else list(oc.result.excluded),
                "synthetic": None if oc.study is None else bool(oc.study.synthetic),
            }
            for oc in sorted(res.studies, key=lambda o: o.name)
        ],
        "failures": [
            {"study": s.study, "step": s.step, "message": s.message} for s in res.failures
        ],
        "scoring": {
            "status": res.scoring.get("status"),
            "runs": {
                k: {
                    "ok": v["ok"],
                    "dir": Path(v["dir"]).relative_to(out).as_posix(),
                    "error": v.get("error"),
                }
                for k, v in sorted(res.scoring.get("runs", {}).items())
            },
            "not_scored": dict(sorted(res.scoring.get("not_scored", {}).items())),
        },
        "tables": sorted(f"summary/{n}.csv" for n in tables),
    }


def _index_report(res: PipelineResult, out: Path, tables: dict[str, pd.DataFrame]) -> Any:
    from psychodrive.report import (
        EDT_COLUMNS,
        Block,
        Cell,
        Column,
        Report,
        Row,
        Section,
        Table,
        badge,
        dfcell,
        edt_rows,
        effect_label,
        equation_list,
        equation_text,
        group_starts,
        num,
        pcell,
        predictors_text,
        table_equation,
        text,
    )

    ordered = sorted(res.studies, key=lambda o: o.name)
    sections = []

    # --- studies
    rows = []
    for oc in ordered:
        link = (
            Markup(f'<a href="{escape(oc.name)}/index.html">{escape(oc.name)}</a>')
            if oc.result is not None
            else escape(oc.name)
        )
        status = badge("ok", "ok") if oc.ok else badge("failed", "bad") + " " + (oc.error or "")
        synth = "" if oc.study is None else ("reconstructed" if oc.study.synthetic else "measured")
        model = (
            Markup(f'<a href="{escape(oc.model_path.relative_to(out).as_posix())}">model file</a>')
            if oc.model_path is not None
            else "–"
        )
        r = oc.result
        rows.append(
            Row(
                [
                    Cell(link, oc.name),
                    text(oc.title),
                    text("–" if oc.study is None else oc.study.design),
                    text("–" if r is None else int(r.n), "num"),
                    text("–" if r is None else len(r.excluded), "num"),
                    Cell(
                        badge("reconstructed", "warn") if synth == "reconstructed" else synth,
                        synth,
                    ),
                    Cell(model, None),
                    Cell(status, "ok" if oc.ok else "failed"),
                ]
            )
        )
    cols = [
        Column("study", "Study report"),
        Column("title", "Title"),
        Column("design", "Design"),
        Column("n", "n", "num"),
        Column("excluded", "Excluded", "num"),
        Column("data", "Data"),
        Column("model", "Objectivation model"),
        Column("status", "Status"),
    ]
    n_fail = len(res.failures)
    intro = f"{len(ordered)} studies under the studies folder; " + (
        "every step succeeded." if not n_fail else f"{n_fail} step(s) failed (see Problems)."
    )
    sections.append(
        Section("studies", "Studies", intro, [Block("table", Table("studies", "", cols, rows))])
    )

    # --- MANOVA (Wilks) across studies
    if "manova_wilks" in tables:
        w = tables["manova_wilks"]
        # each study's own alpha marks its p values (a hard-coded .05 marked p = .015 of a
        # study at alpha = .01 as significant; pages review)
        alphas = {oc.name: float(oc.study.alpha) for oc in res.studies if oc.study is not None}
        rows = []
        for (_, r), group in zip(w.iterrows(), group_starts(w["study"]), strict=True):
            rows.append(
                Row(
                    [
                        text(r["study"] if group or not rows else ""),  # study name once per group
                        text(effect_label(r["effect"])),
                        num(r["value"], 3),
                        num(r["F"], 2),
                        dfcell(r["df1"]),  # with data-v, as every other number here
                        dfcell(r["df2"]),
                        pcell(r["p"], alphas.get(r["study"], 0.05)),
                        # a sentence: keeps a readable width (the table scrolls on a phone)
                        Cell(apa.manova_sentence(r, html=True), None, "prose"),
                    ],
                    group,
                )
            )
        cols = [
            Column("study", "Study"),
            Column("effect", "Effect"),
            Column("value", "Wilks' Λ", "num"),
            Column("F", "F", "num"),
            Column("df1", "df1", "num"),
            Column("df2", "df2", "num"),
            Column("p", "p", "num"),
            Column("apa", "APA"),
        ]
        sections.append(
            Section(
                "manova",
                "Multivariate tests across studies (Wilks' Λ)",
                "Do the factors change the evaluation as a whole? (thesis Tables 3.3, 3.12, 3.17)",
                [Block("table", Table("manova_wilks", "", cols, rows))],
            )
        )

    # --- EDT across studies
    if "edt" in tables:
        blocks = []
        for oc in ordered:
            if oc.result is None or not len(oc.result.edt):
                continue
            blocks.append(Block("h3", {"id": f"edt-{oc.name}", "text": oc.title}))
            blocks.append(
                Block(
                    "table",
                    Table(f"edt-{oc.name}", "", EDT_COLUMNS, edt_rows(oc.result.edt, oc.study)),
                )
            )
        sections.append(
            Section(
                "edt",
                "Evaluation difference thresholds across studies",
                "The stimulus change needed for a significantly different evaluation, per factor, criterion and "
                "stimulus region (as thesis Table 3.20); all studies in summary/edt.csv.",
                blocks,
            )
        )

    # --- objectivation models
    model_blocks = []
    for oc in ordered:
        r = oc.result
        coefs = None if r is None else r.extra.get("logistic")
        if coefs is None or not len(coefs):
            continue
        preds = list(oc.study.predictors)
        units = predictors_text(oc.study)
        eqs = equation_list(
            (c, table_equation(coefs, c, preds))
            for c in oc.study.criterion_names
            if c in set(coefs["criterion"])
        )
        head = f"{oc.title} — predictors {units}"
        model_blocks.append(Block("h3", {"id": f"model-{oc.name}", "text": head}))
        model_blocks.append(Block("html", eqs))
        val = r.extra.get("validation")
        if val is not None and len(val):
            k = int(val["within_ci"].sum())
            model_blocks.append(
                Block(
                    "html",
                    Markup("<p>")
                    + escape(
                        f"Validation against {oc.study.validation}: {k} of {len(val)} predictions inside the "
                        "Wilson 95 % interval of the observed share of high ratings "
                    )
                    + Markup(
                        f'(<a href="{escape(oc.name)}/index.html#validation">details</a>).</p>'
                    ),
                )
            )
    if model_blocks:
        from psychodrive.models import load_model

        pub = load_model("published")
        eqs = equation_list(
            (c.criterion, equation_text(c.intercept, c.slopes, pub.predictor_names))
            for c in pub.criteria
        )
        model_blocks.append(
            Block(
                "h3",
                {
                    "id": "model-published",
                    "text": "Published model (thesis Eqs. 3.1–3.3), built in",
                },
            )
        )
        model_blocks.append(Block("html", eqs))
        sections.append(
            Section(
                "models",
                "Objectivation models",
                Markup(
                    "P(high rating) = 1 / (1 + e<sup>−z</sup>) per criterion; slopes per unit of the "
                    "predictor. Coefficients of all studies in summary/logistic.csv; model files as "
                    "linked in the Studies table."
                ),
                model_blocks,
            )
        )

    # --- scoring
    sc = res.scoring
    if sc.get("status") == "done":
        blocks = []
        runs = sc["runs"]
        ok_runs = {
            k: v for k, v in runs.items() if v["ok"] and isinstance(v.get("table"), pd.DataFrame)
        }
        links = []
        for label, run in sorted(runs.items()):
            rel = Path(run["dir"]).relative_to(out).as_posix()
            if run["ok"]:
                links.append(
                    f'<li><b>{escape(label)}</b> model: <a href="{escape(rel)}/index.html">scored drive-offs</a> '
                    f'(<a href="{escape(rel)}/scores.csv">scores.csv</a>)</li>'
                )
            else:
                links.append(
                    f"<li><b>{escape(label)}</b> model: {badge('failed', 'bad')} {escape(run['error'])}</li>"
                )
        for label, why in sorted(sc.get("not_scored", {}).items()):
            links.append(f"<li><b>{escape(label)}</b> model: not scored: {escape(why)}</li>")
        blocks.append(Block("html", Markup('<ul class="apa">' + "".join(links) + "</ul>")))
        # side by side: every fitted model with the published model's criteria next to it
        pub = ok_runs.get("published")

        def criteria_of(t: pd.DataFrame) -> list[str]:
            return [c for c in t.columns if c.startswith("p_")]

        paired = {
            label
            for label, run in ok_runs.items()
            if label != "published"
            and pub is not None
            and criteria_of(run["table"]) == criteria_of(pub["table"])
            and _same_driveoffs(run["table"], pub["table"])
        }
        for label in sorted(paired):
            tabs = {label: ok_runs[label]["table"], "published": pub["table"]}
            blocks.append(
                Block(
                    "h3",
                    {"id": f"scores-{label}", "text": f"{label} model next to the published model"},
                )
            )
            blocks.append(Block("table", _scores_table(tabs, f"scores-{label}")))
        for label, run in sorted(ok_runs.items()):
            if label in paired or (label == "published" and paired):
                continue
            blocks.append(Block("h3", {"id": f"scores-only-{label}", "text": f"{label} model"}))
            blocks.append(
                Block("table", _scores_table({label: run["table"]}, f"scores-only-{label}"))
            )
        intro = (
            "The simulated APP sweep with and without the electric motor, scored subjectively (probability "
            "of a high rating per criterion, region) and ecologically (clutch heat, drive-off fuel), thesis 5.1.2. "
            "The drive-offs are simulated with reconstructed simulator maps (engine, motor, battery and "
            "controller maps replacing the thesis's unpublished ones), so their clutch heat and fuel are "
            "the reconstruction's, not measurements."
        )
    else:
        blocks = [
            Block("html", Markup("<p>") + escape(sc.get("message", "not run")) + Markup("</p>"))
        ]
        intro = "Simulated drive-offs scored with the objectivation models."
    sections.append(Section("scoring", "Scored drive-offs", intro, blocks))

    # --- problems
    if res.failures:
        rows = [Row([text(s.study), text(s.step), text(s.message)]) for s in res.failures]
        sections.append(
            Section(
                "problems",
                "Problems",
                "These steps failed; the other studies were still processed.",
                [
                    Block(
                        "table",
                        Table(
                            "failures",
                            "",
                            [
                                Column("study", "Study"),
                                Column("step", "Step"),
                                Column("message", "Message"),
                            ],
                            rows,
                        ),
                    )
                ],
            )
        )

    notices = []
    if any(oc.study is not None and oc.study.synthetic for oc in ordered):
        notices.append(
            {
                "title": "Reconstructed data",
                "body": "Studies marked 'reconstructed' hold synthetic ratings generated to match the thesis's published "
                "summary statistics (the raw questionnaires were never published). The statistics are real; the "
                "subjects are not.",
            }
        )
    return Report(
        title="psychodrive: drive-off evaluation studies",
        subtitle="Questionnaires → statistics and EDTs → objectivation models → scored drive-offs",
        meta=f"{len(ordered)} studies · psychodrive {__version__}",
        sections=sections,
        notices=notices,
        footer=Markup("Generated by <b>psychodrive pipeline</b> ") + escape(__version__) + ".",
        figures=[],
    )


def _same_driveoffs(a: pd.DataFrame, b: pd.DataFrame) -> bool:
    """Both score tables list the same drive-offs in the same order (APP and EM)."""
    keys = [c for c in ("app_pct", "em") if c in a.columns and c in b.columns]
    if len(a) != len(b) or not keys:
        return False
    return a[keys].reset_index(drop=True).equals(b[keys].reset_index(drop=True))


def _scores_table(tables: dict[str, pd.DataFrame], table_id: str) -> Any:
    """One row per drive-off: probabilities [%] of each model side by side, region, heat, fuel."""
    from psychodrive.figures import pretty_name
    from psychodrive.report import Cell, Column, Row, Table, badge, num, text

    labels = list(tables)
    first = tables[labels[0]]
    crits = [c[2:] for c in first.columns if c.startswith("p_")]
    multi = len(labels) > 1
    short = {lab: ("published" if lab == "published" else "fitted") for lab in labels}

    def head(title: str, lab: str) -> Any:
        if not multi:
            return title
        return Markup(f"{escape(title)}<br><small>{escape(short[lab])}</small>")

    cols = [Column("app_pct", "APP [%]", "num"), Column("em", "EM", "num")]
    for c in crits:
        for lab in labels:
            cols.append(Column(f"p_{c}:{lab}", head(f"{pretty_name(c)} [%]", lab), "num"))
    for lab in labels:
        cols.append(Column(f"region:{lab}", head("Region", lab)))
    cols += [
        Column("extrapolated", "Extrapolated"),
        Column("heat_J", "Clutch heat [J]", "num"),
        Column("fuel_g", "Fuel [g]", "num"),
    ]
    rows = []
    for i in range(len(first)):
        r = first.iloc[i]
        em = str(r.get("em", ""))
        em_txt = {"with_em": "with EM", "without_em": "without EM"}.get(em, em)
        cells = [num(r.get("app_pct"), 0), Cell(em_txt, em, "num")]
        for c in crits:
            for lab in labels:
                v = tables[lab].iloc[i][f"p_{c}"]
                cells.append(Cell(apa.fmt_num(100 * float(v), 1), f"{float(v):.10g}", "num"))
        for lab in labels:
            cells.append(text(str(tables[lab].iloc[i]["region"])))
        ex = any(bool(tables[lab].iloc[i].get("extrapolated", False)) for lab in labels)
        cells.append(
            Cell(
                badge("yes", "warn") if ex else "no",
                "true" if ex else "false",
            )
        )
        cells += [num(r.get("heat_J"), 0), num(r.get("fuel_g"), 2)]
        rows.append(Row(cells))
    names = " and ".join(
        f"{lab} ({short[lab]})" if multi and lab != "published" else lab for lab in labels
    )
    return Table(
        table_id,
        f"Scores of the {names} model{'s' if multi else ''}",
        cols,
        rows,
        note="Criterion columns: probability of a high rating [%]. "
        "Extrapolated: the drive-off lies outside the predictor range a model was fitted on. "
        f"Criteria: {', '.join(pretty_name(c) for c in crits)}.",
    )
