"""The ``psychodrive`` command line.

Each feature has its own section below; command functions stay thin and call
into the library. User errors are raised as :class:`PsychodriveError` and turned
into a one-line message and exit status 2 by :func:`main`.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.markup import escape

from psychodrive import __version__
from psychodrive._cli import make_app, run_app
from psychodrive.errors import PsychodriveError

app = make_app(
    "psychodrive",
    __version__,
    help="Analyse drive-off rating studies (RM MANOVA/ANOVA, EDTs), fit objectivation "
    "models and write reports.",
    root_doc="psychodrive: subjective evaluation of vehicle drive-offs.",
)
console = Console()
err_console = Console(stderr=True)


# === ingest ===


@app.command(short_help="Merge questionnaire CSVs into STUDY_DIR/responses.csv.")
def ingest(
    study_dir: Annotated[
        Path, typer.Argument(metavar="STUDY_DIR", help="Study folder holding study.toml.")
    ],
    files: Annotated[
        list[Path], typer.Argument(metavar="FILE", help="Questionnaire files to merge.")
    ],
    replace: Annotated[
        bool,
        typer.Option("--replace", help="Allow re-ingested subjects to replace stored ratings."),
    ] = False,
) -> None:
    """Merge questionnaire files into STUDY_DIR/responses.csv (validated, all-or-nothing)."""
    from psychodrive.ingest import ingest_files

    report = ingest_files(study_dir, files, replace=replace)
    for line in report.messages:
        # plain text, unwrapped: file names and subject ids are no rich markup
        console.print(line, markup=False, highlight=False, emoji=False, soft_wrap=True)


# === analyze / edt (statistics) ===


@app.command(short_help="RM statistics, EDTs and the HTML report of a study.")
def analyze(
    study_dir: Annotated[
        Path,
        typer.Argument(
            metavar="STUDY_DIR", help="Study folder holding study.toml and responses.csv."
        ),
    ],
    out: Annotated[
        Path | None,
        typer.Option("--out", help="Output folder (default: reports/<study name>/)."),
    ] = None,
) -> None:
    """RM statistics of a study: descriptives, Shapiro-Wilk, Mauchly, RM ANOVA, MANOVA,
    Bonferroni pairwise comparisons and EDTs (plus logistic objectivation and validation
    tables for studies with predictors), written to DIR/tables/*.csv, DIR/results.json
    and the report DIR/index.html."""
    from psychodrive.analysis import default_out_dir, run_analyze

    result = _with_cv_progress(
        lambda: run_analyze(study_dir, out, option="--out" if out is not None else None)
    )
    dest = out if out is not None else default_out_dir(result.study)
    console.print(
        f"[bold]{escape(result.study.name)}[/]: n = {result.n} subjects"
        + (f", excluded {escape(', '.join(result.excluded))}" if result.excluded else ""),
        emoji=False,
        soft_wrap=True,
    )
    man = result.manova
    if len(man):
        wilks = man[man["statistic"] == "wilks"]
        for row in wilks.itertuples(index=False):
            # plain text: an effect "A:B:" or a note "[...]" is no rich markup/emoji
            if math.isfinite(row.F) and math.isfinite(row.df2):
                stat = (
                    f"Wilks = {row.value:.4g}, "
                    f"F({row.df1:g}, {row.df2:g}) = {row.F:.4g}, p = {row.p:.4g}"
                )
            else:  # it printed "F(12, -2) = nan" for too few subjects
                stat = "Wilks, F and p undefined"
            console.print(
                f"  MANOVA {row.effect}: {stat}" + (f" [{row.note}]" if row.note else ""),
                markup=False,
                emoji=False,
                highlight=False,
                soft_wrap=True,
            )
    for w in result.metadata.get("warnings", []):
        err_console.print(f"warning: {w}", markup=False, emoji=False, soft_wrap=True)
    console.print(
        f"wrote {dest}/ (tables/*.csv, results.json, index.html)",
        markup=False,
        highlight=False,
        soft_wrap=True,
    )


@app.command(short_help="Print the EDT table of a pairwise-comparison CSV.")
def edt(
    pairwise_csv: Annotated[
        Path,
        typer.Argument(
            metavar="PAIRWISE_CSV",
            help="Pairwise table (criterion, factor, level_a, level_b, p_bonf).",
        ),
    ],
    alpha: Annotated[float, typer.Option("--alpha", help="Significance level.")] = 0.05,
) -> None:
    """Print the EDT table (thesis Table 3.20 rule) of a pairwise-comparison CSV as CSV."""
    from psychodrive._io import csv_text
    from psychodrive.edt import edt_from_csv, missing_pairs, read_pairwise_csv

    if not 0.0 < alpha < 1.0:  # an option error, before the file is read (it blamed the file)
        raise PsychodriveError(f"--alpha {alpha:g}: expected a significance level in (0, 1)")
    pw = read_pairwise_csv(pairwise_csv)  # read once: for the table and the note
    table = edt_from_csv(pairwise_csv, alpha, pairwise=pw)
    raw = pw["p_bonf"]
    n_nan = int((raw.isna() | raw.astype(str).str.strip().str.lower().isin(["", "nan"])).sum())
    if n_nan:
        err_console.print(
            f"note: {pairwise_csv}: {n_nan} comparison(s) have no p_bonf (empty or NaN, "
            "e.g. zero variance of the differences); they count as not significant",
            highlight=False,
            soft_wrap=True,
        )
    gone = missing_pairs(pw)
    if gone:  # a lacking pair left its region to the neighbouring pairs, unsaid (review)
        err_console.print(
            f"note: {pairwise_csv}: pair(s) not in the table: {'; '.join(gone)}; the EDT "
            "regions are bounded by the pairs given",
            highlight=False,
            soft_wrap=True,
        )
    sys.stdout.write(csv_text(table))


# === fit / validate / score (objectivation) ===


#: A criterion's leave-one-subject-out cross-validation gets a progress bar from this many
#: subjects on (one refit each; ~10 ms per refit at 100 000 rows, 2.5 min for 3 700
#: subjects and five criteria).
CV_PROGRESS_MIN_SUBJECTS = 200


class _CvBar:
    """The cross-validation's refits as a rich progress bar on stderr (one task per
    criterion), started only for criteria with :data:`CV_PROGRESS_MIN_SUBJECTS` or more
    subjects, so that studies of usual size print nothing extra."""

    def __init__(self) -> None:
        self.bar = None
        self.tasks: dict[str, int] = {}

    def __call__(self, label: str, done: int, total: int) -> None:
        # on a pipe or file a transient bar would only leave a blank line behind
        if total < CV_PROGRESS_MIN_SUBJECTS or not err_console.is_terminal:
            return
        if self.bar is None:
            from rich.progress import MofNCompleteColumn, Progress, TimeRemainingColumn

            columns = (
                *Progress.get_default_columns()[:2],
                MofNCompleteColumn(),
                TimeRemainingColumn(),
            )
            self.bar = Progress(*columns, console=err_console, transient=True)
            self.bar.start()
        if label not in self.tasks:
            self.tasks[label] = self.bar.add_task(f"cross-validating {escape(label)}", total=total)
        self.bar.update(self.tasks[label], completed=done)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.stop()


def _with_cv_progress(run):
    """Call ``run()`` with the cross-validation's progress shown (see :class:`_CvBar`)."""
    from psychodrive.objectivation import cv_progress

    bar = _CvBar()
    try:
        with cv_progress(bar):
            return run()
    finally:
        bar.close()


def _objectivation_table(df, title: str, digits: int = 4):
    """A rich table of a DataFrame (floats to ``digits`` significant digits)."""
    from rich.table import Table

    table = Table(title=escape(title), show_lines=False)
    for c in df.columns:
        table.add_column(escape(str(c)), justify="left" if df[c].dtype == object else "right")
    for row in df.itertuples(index=False):
        table.add_row(*(f"{v:.{digits}g}" if isinstance(v, float) else escape(str(v)) for v in row))
    return table


def _print_table(table) -> None:
    """Print a rich table at its natural width: on a narrow terminal or a pipe (80
    columns) rich would otherwise cut every value to a few characters and '…'."""
    need = console.measure(table, options=console.options.update(max_width=10_000)).maximum
    (console if need <= console.width else Console(width=need)).print(table)


@app.command(short_help="Fit a study's objectivation models (logistic regressions).")
def fit(
    study_dir: Annotated[
        Path,
        typer.Argument(
            metavar="STUDY_DIR", help="Study folder holding study.toml and responses.csv."
        ),
    ],
    out: Annotated[
        Path | None,
        typer.Option(
            "--out",
            help="Model file to write (default: reports/<study>/models/objectivation.json, or objectivation_ordinal.json for --kind ordinal).",
        ),
    ] = None,
    kind: Annotated[
        str,
        typer.Option(
            "--kind",
            help="binary: dichotomised logit (thesis); ordinal: proportional odds on the full "
            "rating scale.",
        ),
    ] = "binary",
) -> None:
    """Fit the objectivation models (logistic regressions) of a study and write a model file."""
    from psychodrive.models import save_model
    from psychodrive.objectivation import COEFFICIENT_COLUMNS, default_model_path, fit_study
    from psychodrive.study import load_study

    if kind not in ("binary", "ordinal"):
        raise PsychodriveError(f"--kind: expected 'binary' or 'ordinal', got {kind!r}")
    from psychodrive._io import check_out_file

    study = load_study(study_dir)
    target = out or default_model_path(study.name, kind)
    check_out_file(
        target, "--out" if out is not None else "model file", model=True, model_study=study.name
    )
    res = _with_cv_progress(lambda: fit_study(study, kind=kind))
    path = save_model(res.model, target)
    coefs = res.coefficients[COEFFICIENT_COLUMNS[:10]]  # criterion ... odds_ratio
    _print_table(
        _objectivation_table(coefs, f"{study.name}: {kind} logit (z, p, CI from clustered SE)")
    )
    stats_cols = [
        "criterion",
        "n_rows",
        "n_subjects",
        "mcfadden_r2",
        "nagelkerke_r2",
        "aic",
        "auc",
        "brier",
        "accuracy",
        "hosmer_lemeshow_p",
        "cv_log_loss",
        "cv_auc",
    ]
    _print_table(
        _objectivation_table(
            res.statistics[stats_cols], "fit statistics (cv = leave-one-subject-out)"
        )
    )
    if kind == "ordinal":
        from psychodrive.objectivation import compare_ordinal_binary

        cmp = compare_ordinal_binary(study, res.model)
        high = "/".join(str(h) for h in study.scale.high)
        _print_table(
            _objectivation_table(
                cmp, f"P(rating in {high}) per profile: observed, ordinal, binary fit"
            )
        )
    for w in res.warnings:
        err_console.print(f"[yellow]warning:[/] {escape(w)}", highlight=False, soft_wrap=True)
    console.print(f"model file written: {escape(str(path))}", highlight=False, soft_wrap=True)


@app.command(short_help="Compare model predictions with observed rating shares.")
def validate(
    model: Annotated[
        str,
        typer.Argument(
            metavar="MODEL", help="'published' or a model file written by 'psychodrive fit'."
        ),
    ],
    validation_study_dir: Annotated[
        Path,
        typer.Argument(
            metavar="VALIDATION_STUDY_DIR", help="Validation study folder (held-out profiles)."
        ),
    ],
    out: Annotated[Path | None, typer.Option("--out", help="Also write the table as CSV.")] = None,
) -> None:
    """Compare model predictions P_R with observed high-rating shares P_E (Table 3.8)."""
    from psychodrive._io import atomic_write_csv, check_out_file
    from psychodrive.models import load_model
    from psychodrive.study import load_study
    from psychodrive.validation import validate_study

    if out is not None:
        from psychodrive.validation import VALIDATION_COLUMNS

        inputs = (model,) if Path(model).exists() else ()
        check_out_file(
            out,
            "--out",
            inputs=inputs,
            expect_columns=tuple(VALIDATION_COLUMNS),
            command="psychodrive validate",
        )
    m = load_model(model)
    import warnings

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        table = validate_study(m, load_study(validation_study_dir))
    for w in [*m.unestimated_warnings(), *(str(c.message) for c in caught)]:
        err_console.print(f"warning: {escape(w)}", highlight=False, soft_wrap=True)
    show = table.copy()
    for c in ("p_observed", "ci_low", "ci_high", "p_model"):
        show[c] = (100 * show[c]).round(1)
    _print_table(
        _objectivation_table(show, f"validation of model {m.name!r} (percent; Wilson 95 % CI)")
    )
    if out is not None:
        atomic_write_csv(out, table)
        console.print(f"written: {escape(str(out))}", highlight=False, soft_wrap=True)


@app.command(short_help="Score drive-offs with an objectivation model file.")
def score(
    metrics_csv: Annotated[
        Path,
        typer.Argument(
            metavar="METRICS_CSV",
            help="CSV of drive-offs with predictor columns (e.g. max_acceleration_mps2, mean_jerk_mps3).",
        ),
    ],
    model: Annotated[
        str, typer.Option("--model", help="'published' or a model file.")
    ] = "published",
    out: Annotated[
        Path | None, typer.Option("--out", help="Output CSV (default: print the CSV to stdout).")
    ] = None,
) -> None:
    """Score drive-offs: P(high rating) per criterion, region and extrapolation flag."""
    from psychodrive._io import csv_text
    from psychodrive.scoring import score_file

    scored = score_file(metrics_csv, model, out)
    for w in scored.attrs.get("model_warnings", []):
        err_console.print(f"warning: {escape(w)}", highlight=False, soft_wrap=True)
    # an input scored before carries the columns this run writes: say they are replaced
    replaced = scored.attrs.get("replaced", [])
    if replaced:
        err_console.print(
            f"note: {escape(str(metrics_csv))} already has column(s) {', '.join(replaced)}; "
            "they are replaced by this model's scores",
            highlight=False,
            soft_wrap=True,
        )
    if out is None:
        sys.stdout.write(csv_text(scored))
    else:
        n_ex = int(scored["extrapolated"].sum())
        console.print(
            f"scored {len(scored)} drive-offs ({n_ex} outside the fitted predictor range): {escape(str(out))}",
            highlight=False,
            soft_wrap=True,
        )


# === synth / plan (reconstructed studies, planner) ===


@app.command(short_help="Generate a synthetic study from a SPEC file.")
def synth(
    study_dir: Annotated[
        Path, typer.Argument(metavar="STUDY_DIR", help="Study folder holding study.toml.")
    ],
    spec: Annotated[
        Path, typer.Option("--spec", help="Generator spec TOML (see psychodrive.synth).")
    ],
    seed: Annotated[
        int | None, typer.Option("--seed", help="Seed (overrides the spec's seed, >= 0).")
    ] = None,
) -> None:
    """Generate a synthetic dataset from SPEC and write it through the ingest path."""
    from psychodrive.synth import synth_study

    if seed is not None and seed < 0:  # typer's range check printed a usage block
        raise PsychodriveError(f"--seed: expected a non-negative integer, got {seed}")

    report = synth_study(study_dir, spec, seed=seed)
    for line in report.messages:
        # plain text, unwrapped: paths and cells are no rich markup
        console.print(line, markup=False, highlight=False, emoji=False, soft_wrap=True)


def _check_plan_folder(folder: Path, name: str) -> None:
    """Refuse a folder holding another study's report (``results.json``) or plan
    (``plan.json``): study 2's plan had been written beside study 1's report, or over study
    1's plan, exit 0 (options review); ``analyze`` refuses the same."""
    import json

    for doc_name, what in (("results.json", "report"), ("plan.json", "plan")):
        f = folder / doc_name
        if not f.is_file():
            continue
        try:
            doc = json.loads(f.read_text(encoding="utf-8"))
            other = doc["metadata"]["study"] if doc_name == "results.json" else doc["study"]
        except (OSError, ValueError, KeyError, TypeError):
            continue
        if isinstance(other, str) and other != name:
            raise PsychodriveError(
                f"--out {folder}: holds the {what} of study {other!r} ({f}); planning {name!r} "
                f"there would mix the two studies' files: choose another folder (default "
                f"reports/{name}/plan)"
            )


@app.command(short_help="Monte-Carlo power of a study design vs. number of subjects.")
def plan(
    study_dir: Annotated[
        Path, typer.Argument(metavar="STUDY_DIR", help="Study folder holding study.toml.")
    ],
    subjects: Annotated[
        str, typer.Option("--subjects", help="Subject counts START:STOP:STEP, a list 10,20 or N.")
    ] = "10:60:5",
    sims: Annotated[
        int, typer.Option("--sims", help="Simulated studies per subject count (1..100000).")
    ] = 1000,
    effects: Annotated[
        str,
        typer.Option("--effects", help="'fitted' (model of the study's data) or a spec TOML file."),
    ] = "fitted",
    seed: Annotated[int, typer.Option("--seed", help="Seed of the simulation (>= 0).")] = 0,
    out: Annotated[
        Path | None, typer.Option("--out", help="Output folder (default reports/<study>/plan).")
    ] = None,
    levels: Annotated[
        list[str] | None,
        typer.Option(
            "--levels",
            help="Candidate levels FACTOR=L1,L2,... (repeatable); effects are interpolated.",
        ),
    ] = None,
) -> None:
    """Monte-Carlo power of the study's analysis vs. number of subjects (power.csv + figure)."""
    from rich.progress import MofNCompleteColumn, Progress, TimeRemainingColumn

    from psychodrive._io import check_not_in_a_study, check_not_input, check_out_folder
    from psychodrive.planner import (
        adapt_spec,
        candidate_study,
        load_effects,
        parse_levels,
        parse_subjects,
        plan_study,
        summary_lines,
        write_plan,
    )
    from psychodrive.study import load_study

    if not 1 <= sims <= 100_000:  # typer's range check printed a usage block
        raise PsychodriveError(f"--sims: expected an integer in 1..100000, got {sims}")
    if seed < 0:
        raise PsychodriveError(f"--seed: expected a non-negative integer, got {seed}")
    counts = parse_subjects(subjects)
    study = load_study(study_dir)
    plan_dir = out if out is not None else Path("reports") / study.name / "plan"
    check_out_folder(plan_dir, "--out" if out is not None else "output folder")
    check_not_in_a_study(plan_dir, "--out" if out is not None else "output folder")
    _check_plan_folder(plan_dir, study.name)
    if effects not in (None, "fitted"):
        # --effects out/effects.toml was rewritten by the run (comments, or the user's
        # spec replaced by its --levels interpolation)
        for name in ("effects.toml", "power.csv", "plan.json", "power.png", "edt.png"):
            check_not_input(plan_dir / name, (effects,), "--out")
    spec, source = load_effects(study, effects)
    if effects in (None, "fitted"):
        # a criterion every subject rates alike was planned at power 0 without a word,
        # where synth had warned (review)
        from psychodrive.synth import rated_values

        for crit, values in rated_values(study.load_responses()).items():
            if len(values) == 1:
                err_console.print(
                    f"warning: criterion {crit!r} of {study.name}: every rating is "
                    f"{values[0]:g}; the fitted effects of a constant criterion are "
                    "none, so its power is 0 (give --effects FILE to plan it)",
                    highlight=False,
                    soft_wrap=True,
                )
    # the spec against the design before the progress bar starts, naming the spec file
    # (README review: the criteria mismatch came after "simulating ... 0/11000", unnamed)
    from psychodrive.synth import check_spec_against_design, design_arrays

    def check(sp, d, what: str) -> None:
        if d.design == "factorial" and len(d.factors) == 2:
            try:
                check_spec_against_design(sp, design_arrays(d), d.criterion_names)
            except PsychodriveError as exc:
                raise PsychodriveError(f"--effects {what}: {exc}") from None

    spec_study = spec  # at the study's tested levels: what effects.toml keeps
    design, reference = study, "auto"
    if levels:
        # the spec fits the study's levels before it is interpolated (an effects.toml of
        # a --levels run with 5 values per factor crashed in the interpolation, review)
        check(spec, study, f"{source} (against the study's levels)")
        design = candidate_study(study, parse_levels(levels, study))
        spec, reference = adapt_spec(spec, study, design), None
        source += " (interpolated to --levels " + " ".join(levels) + ")"
    check(spec, design, source)
    columns = (*Progress.get_default_columns()[:2], MofNCompleteColumn(), TimeRemainingColumn())
    with Progress(*columns, console=err_console, transient=False) as bar:
        task = bar.add_task(f"simulating {study.name}", total=len(counts) * sims)
        result = plan_study(
            design,
            spec,
            counts,
            sims=sims,
            seed=seed,
            progress=lambda k: bar.advance(task, k),
            reference_edt=reference,
        )
    dest = out if out is not None else Path("reports") / study.name / "plan"
    paths = write_plan(result, dest, effects_source=source, spec=spec_study)
    console.print(
        f"{study.name}: {len(counts)} subject counts x {sims} simulated studies in "
        f"{result.meta['elapsed_s']:.1f} s (effects: {escape(source)})"
    )
    if study.synthetic:  # every output built from reconstructed data says so (review)
        console.print(
            f"  {study.name} holds synthetic (reconstructed) ratings, not the original "
            "responses; this plan is built on them",
            soft_wrap=True,
        )
    for line in summary_lines(result.power):
        console.print(f"  {escape(line)}", soft_wrap=True)
    console.print(f"wrote {escape(str(dest))}/{{{', '.join(paths)}}}")


# === pipeline (reports) ===


@app.command(short_help="Analyse, fit, validate and score every study in a folder.")
def pipeline(
    studies: Annotated[
        Path, typer.Option("--studies", help="Folder of study folders (each with a study.toml).")
    ] = Path("studies"),
    out: Annotated[
        Path, typer.Option("--out", help="Output folder of reports, tables and models.")
    ] = Path("reports"),
    jobs: Annotated[
        int | None,
        typer.Option(
            "--jobs", help="Studies analysed in parallel processes (default: cores, max 2)."
        ),
    ] = None,
    quiet: Annotated[bool, typer.Option("--quiet", help="No progress bar.")] = False,
    skip_scoring: Annotated[
        bool, typer.Option("--skip-scoring", help="Do not simulate and score drive-offs.")
    ] = False,
) -> None:
    """Analyse every study, fit and validate the objectivation models, score drive-offs and
    write OUT/index.html linking every study report (exit 1 if any step failed)."""
    from psychodrive._io import check_foreign_outputs, check_not_in_a_study, check_out_folder
    from psychodrive.pipeline import run_pipeline

    check_out_folder(out)
    check_foreign_outputs(out, "psychodrive pipeline")
    o, st = out.resolve(), studies.resolve()
    if o == st or st in o.parents:
        # reports written into every study folder (study CLI review)
        raise PsychodriveError(
            f"--out {out}: is (or lies in) the studies folder {studies}; write the reports "
            "elsewhere (default: reports)"
        )
    # ... nor into another study folder or studies folder (review: --out B/study2 wrote
    # index.html and study1's model into study2's folder)
    check_not_in_a_study(out, "--out")

    res = run_pipeline(
        studies, out, progress=not quiet, console=err_console, jobs=jobs, scoring=not skip_scoring
    )
    for oc in res.studies:
        if oc.ok:
            n = "" if oc.result is None else f" n = {oc.result.n}"
            where = escape(str(oc.out_dir / "index.html"))
            console.print(f"[green]✓[/] {escape(oc.name)}{n}: {where}", highlight=False)
        else:
            # the reason was printed on stderr as the step failed; printing it here again
            # showed every failure twice in a terminal
            steps = ", ".join(s.step for s in res.failures if s.study == oc.name) or "a step"
            console.print(
                f"[red]✗[/] {escape(oc.name)}: {escape(steps)} failed (reason on stderr)",
                highlight=False,
            )
    if res.scoring.get("status") != "done":
        console.print(
            f"[dim]scoring: {escape(res.scoring.get('message', 'not run'))}[/]", highlight=False
        )
    for name, why in sorted(res.scoring.get("not_scored", {}).items()):
        console.print(f"[dim]scoring: {escape(name)} not scored: {escape(why)}[/]", highlight=False)
    if res.index_path is not None:
        console.print(f"summary: {escape(str(res.index_path))}", highlight=False)
    if not res.ok:
        err_console.print(
            f"[bold red]{len(res.failures)} step(s) failed:[/] "
            + "; ".join(escape(f"{s.study} {s.step}") for s in res.failures),
            highlight=False,
        )
        # SystemExit, not typer.Exit: click returns (does not raise) Exit codes when
        # main() runs the app with standalone_mode=False, which would lose the status
        raise SystemExit(1)


def main(argv: list[str] | None = None) -> None:
    """Console-script entry point: run the app, turning user errors into exit status 2."""
    run_app(app, argv)
