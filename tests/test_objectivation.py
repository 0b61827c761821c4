"""Objectivation fits: checked against independent numpy computations and simulations."""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from _clirun import run_cli
from _paths import PUBLISHED, REPO
from psychodrive.errors import InputError, PsychodriveError
from psychodrive.models import load_model, save_model
from psychodrive.objectivation import (
    COEFFICIENT_COLUMNS,
    FIT_COLUMNS,
    auc_score,
    fit_models,
    fit_study,
    log_loss,
    separation_direction,
)

PREDICTORS = ["mean_jerk", "max_acceleration"]
CRITERIA = ["sportiness", "jerkiness", "comfort"]
PROFILES = [(j, a) for j in (5.0, 7.0, 9.0) for a in (2.5, 3.0, 3.5)]  # study 1 design
#: The first columns of tables/logistic.csv as the issue names them (written out here,
#: not taken from COEFFICIENT_COLUMNS, so that the constant is checked against them).
ISSUE_COEFFICIENT_COLUMNS = [
    "criterion",
    "term",
    "estimate",
    "se",
    "se_cluster",
    "z",
    "p",
    "ci_low",
    "ci_high",
]


def simulate(
    n_subjects: int, seed: int = 0, sd_subject: float = 0.0, profiles=PROFILES
) -> pd.DataFrame:
    """Tidy ratings whose P(rating >= 4) follows the published Eqs. 3.1-3.3.

    A subject random intercept (``sd_subject``) makes the repeated measures
    correlated, as in a real study.
    """
    coef = PUBLISHED["study1"]["logistic_models_eq_3_1_to_3_3"]
    rng = np.random.default_rng(seed)
    rows = []
    for s in range(n_subjects):
        u = rng.normal(0.0, sd_subject)
        for pid, (j, a) in enumerate(profiles, start=1):
            for c in CRITERIA:
                z = coef[c]["intercept"] + coef[c]["jerk"] * j + coef[c]["acc"] * a + u
                high = rng.random() < 1.0 / (1.0 + np.exp(-z))
                rating = int(rng.integers(4, 6)) if high else int(rng.integers(1, 4))
                rows.append((f"s{s + 1}", pid, c, rating, a, j))
    return pd.DataFrame(
        rows, columns=["subject", "profile", "criterion", "rating", "max_acceleration", "mean_jerk"]
    )


def design(df: pd.DataFrame, criterion: str):
    sub = df[df["criterion"] == criterion]
    y = sub["rating"].isin([4, 5]).to_numpy(dtype=float)
    X = np.column_stack([np.ones(len(sub)), sub[PREDICTORS].to_numpy(dtype=float)])
    g = pd.factorize(sub["subject"])[0]
    return y, X, g


def newton_logit(y: np.ndarray, X: np.ndarray, iters: int = 50) -> tuple[np.ndarray, np.ndarray]:
    """Independent maximum-likelihood fit: Newton-Raphson on the Bernoulli log-likelihood."""
    b = np.zeros(X.shape[1])
    for _ in range(iters):
        p = 1.0 / (1.0 + np.exp(-X @ b))
        grad = X.T @ (y - p)
        H = X.T @ (X * (p * (1 - p))[:, None])
        step = np.linalg.solve(H, grad)
        b = b + step
        if np.max(np.abs(step)) < 1e-13:
            break
    p = 1.0 / (1.0 + np.exp(-X @ b))
    H = X.T @ (X * (p * (1 - p))[:, None])
    return b, np.linalg.inv(H)


def sandwich_cluster(y: np.ndarray, X: np.ndarray, g: np.ndarray, b: np.ndarray) -> np.ndarray:
    """CRV1 cluster-robust covariance by hand, with statsmodels' small-sample factor
    G/(G-1) * (N-1)/(N-K)."""
    p = 1.0 / (1.0 + np.exp(-X @ b))
    bread = np.linalg.inv(X.T @ (X * (p * (1 - p))[:, None]))
    scores = X * (y - p)[:, None]
    meat = np.zeros((X.shape[1], X.shape[1]))
    for k in np.unique(g):
        s = scores[g == k].sum(axis=0)
        meat += np.outer(s, s)
    n, kp = X.shape
    G = len(np.unique(g))
    return G / (G - 1) * (n - 1) / (n - kp) * bread @ meat @ bread


@pytest.fixture(scope="module")
def small():
    df = simulate(23, seed=3, sd_subject=1.0)
    return df, fit_models(df, PREDICTORS, criteria=CRITERIA)


def test_tables_have_contract_columns(small):
    _, res = small
    assert list(res.coefficients.columns[:9]) == ISSUE_COEFFICIENT_COLUMNS
    assert list(res.coefficients.columns) == COEFFICIENT_COLUMNS
    assert list(res.statistics.columns) == FIT_COLUMNS
    assert list(res.coefficients["term"].unique()) == ["intercept", *PREDICTORS]
    assert (res.statistics["n_rows"] == 207).all()
    assert (res.statistics["n_subjects"] == 23).all()


@pytest.mark.parametrize("criterion", CRITERIA)
def test_ml_fit_matches_independent_newton_raphson(small, criterion):
    df, res = small
    y, X, _ = design(df, criterion)
    b, cov = newton_logit(y, X)
    cm = res.model.criterion(criterion)
    np.testing.assert_allclose(cm.coefficients, b, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(cm.covariance, cov, rtol=1e-6)
    tab = res.coefficients[res.coefficients["criterion"] == criterion]
    np.testing.assert_allclose(tab["se"], np.sqrt(np.diag(cov)), rtol=1e-6)


@pytest.mark.parametrize("criterion", CRITERIA)
def test_cluster_se_matches_hand_sandwich(small, criterion):
    df, res = small
    y, X, g = design(df, criterion)
    b, _ = newton_logit(y, X)
    V = sandwich_cluster(y, X, g, b)
    cm = res.model.criterion(criterion)
    np.testing.assert_allclose(cm.covariance_cluster, V, rtol=1e-6)
    tab = res.coefficients[res.coefficients["criterion"] == criterion]
    se_c = np.sqrt(np.diag(V))
    np.testing.assert_allclose(tab["se_cluster"], se_c, rtol=1e-6)
    # z, p and CI use the clustered SE by default
    np.testing.assert_allclose(tab["z"], b / se_c, rtol=1e-6)
    np.testing.assert_allclose(
        tab["ci_high"] - tab["ci_low"], 2 * 1.959963984540054 * se_c, rtol=1e-6
    )
    np.testing.assert_allclose(tab["odds_ratio"], np.exp(b), rtol=1e-8)


@pytest.mark.parametrize("criterion", CRITERIA)
def test_spss_wald_columns_match_statsmodels_ordinary_logit(small, criterion):
    """z and p use the clustered SE, so a user comparing with SPSS's Variables in the
    Equation saw p = .041 where SPSS prints .187 (study 2 comfort; stats review): SPSS's
    Wald chi2 and its p on the ordinary SE are columns of their own, whatever se_type is."""
    import statsmodels.api as sm

    df, res = small
    y, X, _ = design(df, criterion)
    sm_fit = sm.Logit(y, X).fit(disp=0, tol=1e-12)
    tab = res.coefficients[res.coefficients["criterion"] == criterion]
    np.testing.assert_allclose(tab["wald"], (sm_fit.params / sm_fit.bse) ** 2, rtol=1e-6)
    np.testing.assert_allclose(tab["p_wald"], sm_fit.pvalues, rtol=1e-6)
    assert not np.allclose(tab["p_wald"], tab["p"])  # the clustered p differs


def test_ordinary_se_option_uses_model_based_se():
    df = simulate(23, seed=4, sd_subject=0.5)
    res = fit_models(df, PREDICTORS, criteria=CRITERIA, se_type="ordinary", cv=False)
    tab = res.coefficients
    np.testing.assert_allclose(tab["z"], tab["estimate"] / tab["se"], rtol=1e-10)


def test_fit_statistics_against_definitions(small):
    df, res = small
    y, X, _ = design(df, "sportiness")
    b, _ = newton_logit(y, X)
    p = 1.0 / (1.0 + np.exp(-X @ b))
    llf = float(np.sum(y * np.log(p) + (1 - y) * np.log(1 - p)))
    pbar = y.mean()
    llnull = len(y) * (pbar * np.log(pbar) + (1 - pbar) * np.log(1 - pbar))
    st = res.statistics.set_index("criterion").loc["sportiness"]
    assert st["log_likelihood"] == pytest.approx(llf, rel=1e-9)
    assert st["null_log_likelihood"] == pytest.approx(llnull, rel=1e-9)
    assert st["mcfadden_r2"] == pytest.approx(1 - llf / llnull, rel=1e-9)
    assert st["aic"] == pytest.approx(-2 * llf + 6, rel=1e-9)
    assert st["bic"] == pytest.approx(-2 * llf + 3 * np.log(207), rel=1e-9)
    assert st["brier"] == pytest.approx(np.mean((p - y) ** 2), rel=1e-9)
    assert st["accuracy"] == pytest.approx(np.mean((p >= 0.5) == (y == 1)))
    assert st["n_high"] == int(y.sum())


def test_loso_cv_matches_manual_loop(small):
    df, res = small
    y, X, g = design(df, "comfort")
    held = np.empty(len(y))
    for k in np.unique(g):
        b, _ = newton_logit(y[g != k], X[g != k])
        held[g == k] = 1.0 / (1.0 + np.exp(-X[g == k] @ b))
    st = res.statistics.set_index("criterion").loc["comfort"]
    assert st["cv_log_loss"] == pytest.approx(
        -np.mean(y * np.log(held) + (1 - y) * np.log(1 - held)), rel=1e-7
    )
    assert st["cv_auc"] == pytest.approx(auc_score(y, held), rel=1e-12)
    # out-of-sample loss is worse than in-sample
    assert st["cv_log_loss"] > -st["log_likelihood"] / st["n_rows"]


def test_auc_against_pairwise_count():
    rng = np.random.default_rng(1)
    y = rng.random(60) < 0.4
    p = np.round(rng.random(60), 1)  # ties
    pos, neg = p[y], p[~y]
    brute = np.mean([(a > b) + 0.5 * (a == b) for a in pos for b in neg])
    assert auc_score(y, p) == pytest.approx(brute, abs=1e-12)
    assert np.isnan(auc_score(np.ones(5), np.linspace(0, 1, 5)))
    assert log_loss(np.array([1, 0]), np.array([0.8, 0.2])) == pytest.approx(-np.log(0.8))


@pytest.mark.slow
def test_large_simulation_recovers_published_coefficients():
    df = simulate(2500, seed=11)
    res = fit_models(df, PREDICTORS, criteria=CRITERIA, cv=False)
    coef = PUBLISHED["study1"]["logistic_models_eq_3_1_to_3_3"]
    for c in CRITERIA:
        cm = res.model.criterion(c)
        true = np.array([coef[c]["intercept"], coef[c]["jerk"], coef[c]["acc"]])
        se = np.sqrt(np.diag(cm.covariance_cluster))
        assert np.all(np.abs(cm.coefficients - true) < 4 * se), (c, cm.coefficients, true, se)
        # independent draws: clustered and ordinary SEs agree (within sampling noise)
        np.testing.assert_allclose(se, np.sqrt(np.diag(cm.covariance)), rtol=0.1)


def test_clustered_se_exceed_ordinary_with_subject_effects():
    df = simulate(400, seed=5, sd_subject=2.0)
    res = fit_models(df, PREDICTORS, criteria=["sportiness"], cv=False)
    cm = res.model.criterion("sportiness")
    # the subject effect shifts all of a subject's ratings together: the level of
    # the linear predictor at the design centre (jerk 7, acc 3) is much less
    # certain than independent rows would suggest
    c = np.array([1.0, 7.0, 3.0])
    assert c @ cm.covariance_cluster @ c > 2.0 * (c @ cm.covariance @ c)


def test_separation_is_detected_and_warned(tmp_path, capsys):
    rows = [
        (f"s{s}", pid, "sportiness", 5 if j >= 7 else 2, a, j)
        for s in range(10)
        for pid, (j, a) in enumerate(PROFILES, start=1)
    ]
    df = pd.DataFrame(
        rows, columns=["subject", "profile", "criterion", "rating", "max_acceleration", "mean_jerk"]
    )
    res = fit_models(df, PREDICTORS, criteria=["sportiness"], cv=False)
    assert bool(res.statistics["separation"].iloc[0])
    # no inference from a diverging fit (it printed clustered SEs of 1e-10 and p = 0)
    co = res.coefficients
    assert co[["se", "se_cluster", "z", "p", "ci_low", "ci_high"]].isna().all().all()
    assert np.isfinite(co["estimate"]).all()
    assert res.model.criterion("sportiness").covariance is None
    hl = res.statistics[["hosmer_lemeshow_chi2", "hosmer_lemeshow_df", "hosmer_lemeshow_p"]]
    assert hl.isna().all().all()  # it showed p = 1.000 beside the blank SEs
    save_model(res.model, tmp_path / "sep.json")  # still a valid model file
    # a tool that uses the file says what its numbers are (score printed P = 0.56 at a
    # boundary that any value between the groups fits as well, without a word; review)
    from psychodrive.models import load_model
    from psychodrive.scoring import score_table

    m = load_model(tmp_path / "sep.json")
    (msg,) = m.unestimated_warnings()
    assert "criterion 'sportiness'" in msg and "(quasi-)separated" in msg
    x = pd.DataFrame({"max_acceleration_mps2": [3.0], "mean_jerk_mps3": [6.5]})
    assert score_table(x, m).attrs["model_warnings"] == [msg]
    assert load_model("published").unestimated_warnings() == []
    # a fit that did not converge (e.g. an ordinal one) is not called separated (diff review)
    from dataclasses import replace as dc_replace

    cm = m.criteria[0]
    nc = dc_replace(
        m, criteria=(dc_replace(cm, fit={**cm.fit, "separation": None, "converged": False}),)
    )
    (msg_nc,) = nc.unestimated_warnings()
    assert "did not converge" in msg_nc and "separated" not in msg_nc
    from _clirun import run_cli

    x.to_csv(tmp_path / "m.csv", index=False)
    capsys.readouterr()
    assert run_cli(["score", str(tmp_path / "m.csv"), "--model", str(tmp_path / "sep.json")]) == 0
    assert f"warning: {msg}" in " ".join(capsys.readouterr().err.split())
    assert any("separated" in w for w in res.warnings)
    # non-convergence is said once, in our words (not statsmodels' "Check mle_retvals")
    assert not any("mle_retvals" in w for w in res.warnings)
    assert sum("did not converge" in w for w in res.warnings) <= 1
    y, X, _ = design(df, "sportiness")
    b = separation_direction(y, X)
    s = 2 * y - 1
    assert b is not None and np.all(s * (X @ b) >= -1e-9) and np.sum(s * (X @ b)) > 0


def test_a_separated_cross_validation_fold_is_left_out_and_named():
    """Full data not separated, but one subject holds the only high rating below 3.5 m/s²:
    without it the training fold is separated, and its last Newton iterate predicted
    P(high) = 2.8e-10 for that row, 44 % of the whole cv_log_loss (review). The fold is now
    left out with a warning."""
    from psychodrive.objectivation import fit_models

    rng = np.random.default_rng(0)
    rows = []
    for s in range(12):
        for i, acc in enumerate([2.5, 3.0, 3.5]):
            for j, jerk in enumerate([5.0, 7.0, 9.0]):
                r = 2 if acc < 3.5 else int(rng.integers(1, 6))
                if s == 0 and acc == 3.0 and jerk == 5.0:
                    r = 5
                rows.append(
                    dict(subject=f"S{s:02d}", profile=3 * i + j + 1, criterion="c", rating=r,
                         max_acceleration=acc, mean_jerk=jerk)
                )  # fmt: skip
    d = pd.DataFrame(rows)
    f = fit_models(d, ["max_acceleration", "mean_jerk"], cv=True)
    st = f.statistics.iloc[0]
    assert not st["separation"]
    assert any("1 of 12 leave-one-subject-out training folds" in w for w in f.warnings)
    # the other 11 folds: the log-loss of their held-out rows, refitted here with
    # statsmodels directly (S00's fold is the separated one)
    import statsmodels.api as sm

    y = d["rating"].isin([4, 5]).to_numpy(float)
    X = sm.add_constant(d[["max_acceleration", "mean_jerk"]].to_numpy(float))
    losses = []
    for s in sorted(d["subject"].unique())[1:]:
        test = (d["subject"] == s).to_numpy()
        b = sm.Logit(y[~test], X[~test]).fit(disp=0).params
        p = 1.0 / (1.0 + np.exp(-(X[test] @ b)))
        losses += list(-(y[test] * np.log(p) + (1 - y[test]) * np.log(1 - p)))
    assert st["cv_log_loss"] == pytest.approx(np.mean(losses), rel=1e-6)
    assert st["cv_log_loss"] < 0.3 and np.isfinite(st["cv_auc"])  # it was 0.460


def test_no_separation_on_overlapping_data(small):
    df, res = small
    assert not res.statistics["separation"].any()
    assert separation_direction(*design(df, "jerkiness")[:2]) is None


def test_constant_outcome_is_a_clear_error():
    df = simulate(5, seed=1)
    df.loc[df["criterion"] == "comfort", "rating"] = 2
    with pytest.raises(InputError, match="comfort.*all .* ratings are low"):
        fit_models(df, PREDICTORS, criteria=CRITERIA, cv=False)


def test_missing_predictor_column_and_missing_ratings():
    df = simulate(5, seed=1)
    with pytest.raises(InputError, match="missing column.*app"):
        fit_models(df, ["app"], cv=False)
    with pytest.raises(PsychodriveError, match="no predictors"):
        fit_models(df, [], cv=False)
    df2 = df.copy()
    df2["rating"] = df2["rating"].astype("Int64")
    df2.loc[0:8, "rating"] = pd.NA
    res = fit_models(df2, PREDICTORS, criteria=CRITERIA, cv=False)
    assert res.statistics["n_rows"].sum() == len(df) - 9


def test_fit_save_load_predict_round_trip(small, tmp_path):
    df, res = small
    path = save_model(res.model, tmp_path / "m" / "objectivation.json")
    loaded = load_model(path)
    grid = pd.DataFrame(
        {"mean_jerk": np.linspace(2, 12, 11), "max_acceleration": np.linspace(1, 5, 11)}
    )
    pd.testing.assert_frame_equal(loaded.predict(grid), res.model.predict(grid), rtol=1e-14, atol=0)
    for a, b in zip(loaded.criteria, res.model.criteria, strict=True):
        np.testing.assert_array_equal(a.covariance_cluster, b.covariance_cluster)
    assert loaded.predictors[0].range == (5.0, 9.0)
    assert loaded.predictors[1].range == (2.5, 3.5)
    assert loaded.predictors[0].column == "mean_jerk_mps3"


def test_ordinal_fit_recovers_proportional_odds_and_p_high():
    from statsmodels.miscmodels.ordinal_model import OrderedModel

    rng = np.random.default_rng(7)
    beta = np.array([-0.5, -1.2])  # comfort-like: falls with jerk and acceleration
    cuts = np.array([-8.0, -6.5, -5.0, -3.8])
    rows = []
    for s in range(300):
        for pid, (j, a) in enumerate(PROFILES, start=1):
            lat = beta @ [j, a] + rng.logistic()
            rows.append((f"s{s}", pid, "comfort", int(np.searchsorted(cuts, lat)) + 1, a, j))
    df = pd.DataFrame(
        rows, columns=["subject", "profile", "criterion", "rating", "max_acceleration", "mean_jerk"]
    )
    res = fit_models(df, PREDICTORS, criteria=["comfort"], kind="ordinal", cv=False)
    cm = res.model.criterion("comfort")
    se = np.sqrt(np.diag(cm.covariance_cluster))
    assert np.all(np.abs(np.array(cm.slopes) - beta) < 4 * se[1:])
    assert abs(cm.intercept - (-cuts[2])) < 4 * se[0]
    assert [r for r, _ in cm.cutpoints] == [1, 2, 3, 4]
    # P(rating >= 4) equals the sum of OrderedModel's category probabilities 4 and 5
    x = df[df["criterion"] == "comfort"][PREDICTORS].to_numpy(dtype=float)
    om = OrderedModel(df["rating"].to_numpy(), x, distr="logit")
    params = np.concatenate(
        [cm.slopes, [cm.cutpoints[0][1]], np.log(np.diff([t for _, t in cm.cutpoints]))]
    )
    probs = om.predict(params, exog=x[:9])
    mine = res.model.predict(pd.DataFrame(x[:9], columns=PREDICTORS))["p_comfort"].to_numpy()
    np.testing.assert_allclose(mine, probs[:, 3:].sum(axis=1), rtol=1e-10)


def _make_study(tmp_path: Path, df: pd.DataFrame) -> Path:
    dst = tmp_path / "study1_acc_jerk"
    dst.mkdir()
    shutil.copy(REPO / "studies" / "study1_acc_jerk" / "study.toml", dst / "study.toml")
    canon = df[["subject", "profile", "criterion", "rating"]]
    canon.to_csv(dst / "responses.csv", index=False)
    return dst


def test_fit_study_reads_predictors_and_units_from_study(tmp_path):
    from psychodrive.study import load_study

    df = simulate(23, seed=8, sd_subject=1.0)
    res = fit_study(load_study(_make_study(tmp_path, df)))
    assert res.model.predictor_names == tuple(PREDICTORS)
    assert [p.unit for p in res.model.predictors] == ["m/s^3", "m/s^2"]
    assert res.model.high == (4, 5)
    direct = fit_models(df, PREDICTORS, criteria=CRITERIA)
    np.testing.assert_allclose(
        res.coefficients["estimate"], direct.coefficients["estimate"], rtol=1e-10
    )


def test_cli_fit_writes_valid_model_file(tmp_path, capsys):
    df = simulate(23, seed=9, sd_subject=1.0)
    study = _make_study(tmp_path, df)
    out = tmp_path / "model.json"
    assert run_cli(["fit", str(study), "--out", str(out)]) == 0
    m = load_model(out)
    assert m.study == "study1_acc_jerk" and m.criterion_names == tuple(CRITERIA)
    printed = capsys.readouterr().out
    assert "model file written" in printed
    # captured output is 80 columns wide: the tables must still show whole values
    assert "…" not in printed
    est = m.criterion("sportiness").coefficients[2]
    assert re.search(rf"│ +max_acceleration +│ +{re.escape(f'{est:.4g}')} +│", printed)
    assert str(out) in printed.splitlines()[-1]  # the path is not wrapped
    assert "cv_log_loss" in printed and "se_cluster" in printed


def test_cv_progress_reports_every_refit(small):
    """The leave-one-subject-out refits are reported per criterion (one per subject, also
    where a refit is skipped), binary and ordinal; outside the block nothing is called."""
    from psychodrive.objectivation import cv_progress

    df, _ = small
    seen: dict[str, list[tuple[int, int]]] = {}

    def cb(label, done, total):
        seen.setdefault(label, []).append((done, total))

    with cv_progress(cb):
        fit_models(df, PREDICTORS, criteria=CRITERIA)
        fit_models(df, PREDICTORS, criteria=CRITERIA[:1], kind="ordinal")
    n = df["subject"].nunique()
    expect = [f"{c} (binary)" for c in CRITERIA] + [f"{CRITERIA[0]} (ordinal)"]
    assert list(seen) == expect
    for calls in seen.values():
        assert calls == [(k, n) for k in range(n + 1)]
    fit_models(df, PREDICTORS, criteria=CRITERIA[:1])  # no receiver: no calls, no error
    assert len(seen) == len(expect)


def test_cli_fit_shows_cross_validation_progress_for_large_studies(tmp_path, monkeypatch):
    """fit shows a progress bar for the cross-validation of criteria with many subjects
    (here the threshold is lowered to the test study's 23); a usual study prints none."""
    import io

    from rich.console import Console

    import psychodrive.cli as cli

    df = simulate(23, seed=9, sd_subject=1.0)
    study = _make_study(tmp_path, df)
    outputs = []
    for threshold in (23, 24):
        buf = io.StringIO()
        monkeypatch.setattr(cli, "err_console", Console(file=buf, force_terminal=True, width=100))
        monkeypatch.setattr(cli, "CV_PROGRESS_MIN_SUBJECTS", threshold)
        assert run_cli(["fit", str(study), "--out", str(tmp_path / f"m{threshold}.json")]) == 0
        outputs.append(buf.getvalue())
    assert all(f"cross-validating {c} (binary)" in outputs[0] for c in CRITERIA)
    assert "cross-validating" not in outputs[1]
    # --kind ordinal: the ordinal refits show, and the binary comparison runs no refits
    # (it ran a silent second cross-validation)
    buf = io.StringIO()
    monkeypatch.setattr(cli, "err_console", Console(file=buf, force_terminal=True, width=100))
    monkeypatch.setattr(cli, "CV_PROGRESS_MIN_SUBJECTS", 23)
    assert run_cli(["fit", str(study), "--kind", "ordinal", "--out", str(tmp_path / "o.json")]) == 0
    shown = buf.getvalue()
    assert f"cross-validating {CRITERIA[0]} (ordinal)" in shown
    assert "(binary)" not in shown
    # not a terminal: no bar, not even the blank line a transient bar leaves
    buf = io.StringIO()
    monkeypatch.setattr(cli, "err_console", Console(file=buf, force_terminal=False, width=100))
    assert run_cli(["fit", str(study), "--out", str(tmp_path / "p.json")]) == 0
    assert buf.getvalue() == ""


def test_cli_fit_bad_study_exits_2(tmp_path, capsys):
    assert run_cli(["fit", str(tmp_path / "nope")]) == 2
    assert "nope: no such study folder" in capsys.readouterr().err
    (tmp_path / "empty").mkdir()
    assert run_cli(["fit", str(tmp_path / "empty")]) == 2
    assert "study.toml" in capsys.readouterr().err


BUNDLED = REPO / "studies" / "study1_acc_jerk"


@pytest.mark.skipif(
    not (BUNDLED / "responses.csv").exists(), reason="study 1 responses not bundled"
)
def test_bundled_study1_fit_is_consistent_with_eqs_3_1_to_3_3():
    from psychodrive.study import load_study

    res = fit_study(load_study(BUNDLED))
    coef = PUBLISHED["study1"]["logistic_models_eq_3_1_to_3_3"]
    assert (res.statistics["n_rows"] == coef["n_points"]).all()
    assert (res.statistics["n_subjects"] == PUBLISHED["study1"]["subjects"]).all()
    for c in CRITERIA:
        cm = res.model.criterion(c)
        true = np.array([coef[c]["intercept"], coef[c]["jerk"], coef[c]["acc"]])
        se = np.sqrt(np.diag(cm.covariance_cluster))
        # the reconstructed responses were generated to reproduce the published
        # models; the fit must agree within sampling error (3 clustered SEs)
        assert np.all(np.abs(cm.coefficients - true) < 3 * se), (c, cm.coefficients, true, se)
        assert np.sign(cm.slopes).tolist() == np.sign(true[1:]).tolist()


@pytest.mark.skipif(
    not (BUNDLED / "responses.csv").exists(), reason="study 1 responses not bundled"
)
def test_analysis_extras_on_bundled_study():
    from psychodrive.objectivation import analysis_extras
    from psychodrive.study import load_study

    ex = analysis_extras(load_study(BUNDLED))
    assert list(ex["logistic"].columns) == COEFFICIENT_COLUMNS
    assert list(ex["logistic_fit"].columns) == FIT_COLUMNS
    assert len(ex["logistic"]) == 9
    if "validation" in ex:
        v = ex["validation"]
        p = ex["model"].predict(v[PREDICTORS])
        got = [p.at[i, f"p_{c}"] for i, c in zip(v.index, v["criterion"], strict=True)]
        np.testing.assert_allclose(v["p_model"], got)
    import dataclasses

    assert analysis_extras(dataclasses.replace(load_study(BUNDLED), predictors=())) == {}


def test_cli_fit_ordinal_and_validate(tmp_path, capsys):
    df = simulate(23, seed=12, sd_subject=1.0)
    study = _make_study(tmp_path, df)
    out = tmp_path / "ord.json"
    assert run_cli(["fit", str(study), "--kind", "ordinal", "--out", str(out)]) == 0
    m = load_model(out)
    assert m.kind == "ordinal" and all(c.cutpoints for c in m.criteria)
    # the ordinal fit is cross-validated too (held-out P(high) per subject)
    for c in m.criteria:
        assert np.isfinite(c.fit["cv_log_loss"]) and 0.5 < c.fit["cv_auc"] <= 1
    assert run_cli(["fit", str(study), "--kind", "probit"]) == 2
    assert "--kind" in capsys.readouterr().err
    vout = tmp_path / "v.csv"
    vstudy = REPO / "studies" / "study1_validation"
    if (vstudy / "responses.csv").exists():
        assert run_cli(["validate", "published", str(vstudy), "--out", str(vout)]) == 0
        v = pd.read_csv(vout)
        assert len(v) == 9 and set(v["criterion"]) == set(CRITERIA)
    assert run_cli(["validate", str(tmp_path / "none.json"), str(vstudy)]) == 2


@pytest.mark.skipif(
    not (BUNDLED / "responses.csv").exists(), reason="study 1 responses not bundled"
)
def test_analyze_writes_logistic_tables(tmp_path):
    from psychodrive.analysis import run_analyze
    from psychodrive.study import load_study

    run_analyze(BUNDLED, tmp_path / "out")
    coefs = pd.read_csv(tmp_path / "out" / "tables" / "logistic.csv")
    fit = pd.read_csv(tmp_path / "out" / "tables" / "logistic_fit.csv")
    assert list(coefs.columns[:9]) == ISSUE_COEFFICIENT_COLUMNS
    assert coefs["term"].tolist()[:3] == ["intercept", "mean_jerk", "max_acceleration"]
    assert list(fit.columns) == FIT_COLUMNS and len(fit) == 3
    direct = fit_study(load_study(BUNDLED))
    np.testing.assert_allclose(coefs["estimate"], direct.coefficients["estimate"], rtol=1e-9)


def test_profile_predictions_against_group_means(small):
    from psychodrive.objectivation import profile_predictions

    df, res = small
    t = profile_predictions(res.model, df)
    assert len(t) == 27 and (t["n"] == 23).all()
    manual = df.assign(h=df["rating"].isin([4, 5])).groupby(["profile", "criterion"])["h"].mean()
    for _, r in t.iterrows():
        assert r["p_observed"] == pytest.approx(manual[(r["profile"], r["criterion"])])
        cm = res.model.criterion(r["criterion"])
        z = cm.intercept + cm.slopes[0] * r["mean_jerk"] + cm.slopes[1] * r["max_acceleration"]
        assert r["p_model"] == pytest.approx(1 / (1 + np.exp(-z)), rel=1e-12)
    # ML logit with an intercept: mean predicted = mean observed (score equation)
    for c in CRITERIA:
        sub = t[t["criterion"] == c]
        assert sub["p_model"].mean() == pytest.approx(sub["p_observed"].mean(), abs=1e-8)


def test_nonfinite_predictor_is_an_input_error():
    df = simulate(3, seed=2)
    df.loc[df["profile"] == 4, "mean_jerk"] = np.nan
    with pytest.raises(InputError, match="'mean_jerk' has no finite value for profile 4"):
        fit_models(df, PREDICTORS, cv=False)


def test_collinear_predictors_are_a_clear_error():
    df = simulate(5, seed=2).assign(double_jerk=lambda d: 2 * d["mean_jerk"])
    with pytest.raises(InputError, match="collinear.*rank 2 < 3"):
        fit_models(df, ["mean_jerk", "double_jerk"], cv=False)
    with pytest.raises(InputError, match="collinear"):
        fit_models(df, ["mean_jerk", "double_jerk"], kind="ordinal", cv=False)


def test_ordinal_intercept_covariance_by_numerical_delta_method():
    from statsmodels.miscmodels.ordinal_model import OrderedModel

    df = simulate(40, seed=21, sd_subject=0.5)
    res = fit_models(df, PREDICTORS, criteria=["sportiness"], kind="ordinal", cv=False)
    cm = res.model.criterion("sportiness")
    sub = df[df["criterion"] == "sportiness"]
    x = sub[PREDICTORS].to_numpy(dtype=float)
    mod = OrderedModel(sub["rating"].to_numpy(), x, distr="logit")
    fit = mod.fit(method="bfgs", maxiter=2000, disp=0)
    labels = np.unique(sub["rating"])
    c = int(np.searchsorted(labels, 3))  # cut between rating 3 and 4

    def f(params):  # (intercept, slopes) = (-theta_c, beta)
        theta = mod.transform_threshold_params(params)[1:-1]
        return np.concatenate([[-theta[c]], params[:2]])

    p0 = np.asarray(fit.params)
    jac = np.empty((3, p0.size))
    for i in range(p0.size):
        h = 1e-6 * max(1.0, abs(p0[i]))
        e = np.zeros_like(p0)
        e[i] = h
        jac[:, i] = (f(p0 + e) - f(p0 - e)) / (2 * h)
    np.testing.assert_allclose(cm.coefficients, f(p0), rtol=1e-4, atol=1e-6)
    np.testing.assert_allclose(
        cm.covariance, jac @ np.asarray(fit.cov_params()) @ jac.T, rtol=1e-3, atol=1e-8
    )


# ---------------------------------------------------------------- SPSS-style fit statistics


def test_spss_fit_statistics_of_study1_against_direct_computations():
    """-2LL, Cox & Snell and Nagelkerke R² from the Bernoulli likelihood of the fitted
    probabilities, and the classification table at .5, counted directly (an independent
    review computed -2LL 241.60 / 225.22 / 250.08 and Nagelkerke .254 / .111 / .212)."""
    from psychodrive.models import logistic
    from psychodrive.study import load_study

    st = load_study(REPO / "studies" / "study1_acc_jerk")
    res = fit_study(st)
    tab = res.statistics.set_index("criterion")
    responses = st.load_responses()
    expect = {
        "sportiness": (241.60, 0.254),
        "jerkiness": (225.22, 0.111),
        "comfort": (250.08, 0.212),
    }
    for crit, (m2ll, nag) in expect.items():
        row = tab.loc[crit]
        cm = res.model.criterion(crit)
        y, X, _ = design(responses, crit)
        p = logistic(X @ np.array([cm.intercept, *cm.slopes]))
        ll = float(np.sum(y * np.log(p) + (1 - y) * np.log1p(-p)))
        ybar = y.mean()
        ll0 = float(len(y) * (ybar * np.log(ybar) + (1 - ybar) * np.log1p(-ybar)))
        n = len(y)
        cs = 1.0 - (np.exp(ll0) / np.exp(ll)) ** (2.0 / n)
        assert row["neg2_log_likelihood"] == pytest.approx(-2.0 * ll, rel=1e-9)
        assert row["neg2_log_likelihood"] == pytest.approx(m2ll, abs=0.005)
        assert row["cox_snell_r2"] == pytest.approx(cs, rel=1e-9)
        assert row["nagelkerke_r2"] == pytest.approx(
            cs / (1.0 - np.exp(ll0) ** (2.0 / n)), rel=1e-9
        )
        assert row["nagelkerke_r2"] == pytest.approx(nag, abs=5e-4)
        assert 0.0 < row["cox_snell_r2"] < row["nagelkerke_r2"] < 1.0
        tp = int(np.sum((p >= 0.5) & (y == 1)))
        tn = int(np.sum((p < 0.5) & (y == 0)))
        assert row["sensitivity"] == pytest.approx(tp / y.sum())
        assert row["specificity"] == pytest.approx(tn / (n - y.sum()))
        assert row["accuracy"] == pytest.approx((tp + tn) / n)
        # nine profiles: one Hosmer-Lemeshow group each, df 7
        assert row["hosmer_lemeshow_groups"] == 9 and row["hosmer_lemeshow_df"] == 7


def test_hosmer_lemeshow_equals_pearson_chi2_of_the_2_by_g_table():
    """With one group per profile the HL statistic is Pearson's χ² of the observed vs
    expected 2 × g table (high and low counts)."""
    from psychodrive.objectivation import hosmer_lemeshow

    rng = np.random.default_rng(5)
    p_prof = rng.uniform(0.05, 0.95, 7)
    p = np.repeat(p_prof, 30)
    y = (rng.uniform(size=p.size) < p).astype(float)
    hl = hosmer_lemeshow(y, p)
    o1 = y.reshape(7, 30).sum(axis=1)
    e1 = p_prof * 30
    pearson = np.sum((o1 - e1) ** 2 / e1 + ((30 - o1) - (30 - e1)) ** 2 / (30 - e1))
    assert hl["groups"] == 7 and hl["df"] == 5
    assert hl["chi2"] == pytest.approx(pearson, rel=1e-12)
    # row order does not matter, and ties never split across groups
    perm = rng.permutation(p.size)
    assert hosmer_lemeshow(y[perm], p[perm])["chi2"] == pytest.approx(hl["chi2"], rel=1e-12)


def test_hosmer_lemeshow_is_calibrated_for_a_correct_model():
    """Monte Carlo: data from a true logistic model with a continuous predictor (deciles of
    risk, g = 10, df 8), refitted by maximum likelihood; HL rejects about 5 % at α = .05
    (SE 1 point with 500 samples); a model missing the quadratic term is rejected."""
    import statsmodels.api as sm

    from psychodrive.objectivation import hosmer_lemeshow

    rng = np.random.default_rng(11)
    rej, rej_wrong = 0, 0
    sims = 500
    for _ in range(sims):
        x = rng.uniform(-2, 2, 300)
        X = sm.add_constant(x)
        y = (rng.uniform(size=300) < 1 / (1 + np.exp(-(0.3 + 1.2 * x)))).astype(float)
        p = sm.Logit(y, X).fit(disp=0).predict(X)
        hl = hosmer_lemeshow(y, p)
        assert hl["groups"] == 10 and hl["df"] == 8
        rej += hl["p"] < 0.05
        y2 = (rng.uniform(size=300) < 1 / (1 + np.exp(-(-1.0 + 2.0 * x * x)))).astype(float)
        p2 = sm.Logit(y2, X).fit(disp=0).predict(X)
        rej_wrong += hosmer_lemeshow(y2, p2)["p"] < 0.05
    assert 0.025 <= rej / sims <= 0.08
    assert rej_wrong / sims > 0.9


def test_hosmer_lemeshow_with_too_few_groups_is_undefined_and_says_why():
    """Thirteen profiles, one rated 200 times and the rest twice: the dominant block of equal
    probabilities spans deciles 1-9, so the deciles of risk form 2 groups. HL is NaN and the
    warning names the criterion and the reason (a blank cell with no reason before)."""
    rng = np.random.default_rng(3)
    rows = []
    for k, j in enumerate(np.linspace(4.0, 10.0, 13)):
        a = 2.5 + 0.1 * (k % 3)
        p = 1.0 / (1.0 + np.exp(-(j - 7.0)))
        for i in range(200 if k == 6 else 2):
            rating = 4 if rng.uniform() < p else 2
            rows.append((f"s{i % 20}", k + 1, "sportiness", rating, a, j))
    df = pd.DataFrame(
        rows, columns=["subject", "profile", "criterion", "rating", "max_acceleration", "mean_jerk"]
    )
    res = fit_models(df, PREDICTORS, criteria=["sportiness"], cv=False)
    st = res.statistics.iloc[0]
    assert st["hosmer_lemeshow_groups"] == 2
    assert np.isnan(st["hosmer_lemeshow_chi2"]) and np.isnan(st["hosmer_lemeshow_p"])
    msg = [w for w in res.warnings if "Hosmer-Lemeshow" in w]
    assert len(msg) == 1 and "'sportiness'" in msg[0] and "2 group(s)" in msg[0]
    # the same profiles rated evenly form their groups and get no such warning
    even = df.groupby("profile", group_keys=False).head(2)
    res2 = fit_models(even, PREDICTORS, criteria=["sportiness"], cv=False)
    assert res2.statistics.iloc[0]["hosmer_lemeshow_groups"] >= 3
    assert not any("Hosmer-Lemeshow" in w for w in res2.warnings)


def test_too_few_subjects_for_clustered_ses_is_warned():
    """Study CLI review: with 2 subjects and 3 coefficients the cluster-robust SEs (rank
    <= G - 1) gave z, p and CIs without a word."""
    df = simulate(23, seed=3, sd_subject=1.0)
    keep = sorted(df["subject"].unique())
    few = df[df["subject"].isin(keep[:2])]
    res = fit_models(few, PREDICTORS, criteria=CRITERIA)
    msgs = [w for w in res.warnings if "subjects for 3 coefficients" in w]
    assert msgs, res.warnings
    big = fit_models(df, PREDICTORS, criteria=CRITERIA)
    assert not [w for w in big.warnings if "coefficients: the subject-clustered" in w]


@pytest.mark.parametrize("kind", ["binary", "ordinal"])
def test_one_subject_is_a_clear_error_not_a_traceback(kind):
    """Study CLI review: a one-subject study ended in ZeroDivisionError (CRV1's G/(G-1))."""
    df = simulate(23, seed=3, sd_subject=1.0)
    one = df[df["subject"] == sorted(df["subject"].unique())[0]]
    for se, cv in (("cluster", True), ("ordinary", False)):
        with pytest.raises(InputError, match=r"one\.csv: only 1 subject\(s\) rated.*least 2"):
            fit_models(
                one, PREDICTORS, criteria=CRITERIA, kind=kind, where="one.csv", se_type=se, cv=cv
            )
    two = df[df["subject"].isin(sorted(df["subject"].unique())[:2])]
    assert len(fit_models(two, PREDICTORS, criteria=CRITERIA, kind=kind).model.criteria) == 3
