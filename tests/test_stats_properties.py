"""Closed-form identities, invariances and input handling of psychodrive.stats."""

from __future__ import annotations

import warnings

import numpy as np
import pandas as pd
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from scipy import stats as sps

from psychodrive.errors import InputError
from psychodrive.stats import (
    descriptives,
    effect_matrices,
    hotelling_one_sample,
    normality,
    orthonormal_contrasts,
    pairwise_tests,
    prepare_rm,
    rm_anova,
    rm_batch,
    rm_manova,
    sphericity,
    transform_scores,
    univariate_rm,
)


def tidy(Y: np.ndarray, lev_a=None, lev_b=None, subjects=None, criteria=None) -> pd.DataFrame:
    n, a, b, c = Y.shape
    lev_a = lev_a if lev_a is not None else [float(i + 1) for i in range(a)]
    lev_b = lev_b if lev_b is not None else [10.0 * (j + 1) for j in range(b)]
    subjects = subjects if subjects is not None else [f"s{i + 1}" for i in range(n)]
    criteria = criteria if criteria is not None else [f"c{k}" for k in range(c)]
    s, i, j, k = np.meshgrid(np.arange(n), np.arange(a), np.arange(b), np.arange(c), indexing="ij")
    return pd.DataFrame(
        {
            "subject": np.asarray(subjects, dtype=object)[s.ravel()],
            "criterion": np.asarray(criteria, dtype=object)[k.ravel()],
            "A": np.asarray(lev_a)[i.ravel()],
            "B": np.asarray(lev_b)[j.ravel()],
            "rating": Y.ravel(),
        }
    )


def random_Y(seed: int, n: int, a: int, b: int, c: int, integer: bool = False) -> np.ndarray:
    rng = np.random.default_rng(seed)
    Y = (
        rng.normal(size=(n, 1, 1, c))
        + rng.normal(size=(1, a, b, c)) * 0.5
        + rng.normal(size=(n, a, b, c)) * rng.uniform(0.5, 2.0, size=(1, a, 1, 1))
    )
    return np.clip(np.rint(Y + 3), 1, 5) if integer else Y


ALL = (rm_anova, sphericity, rm_manova, pairwise_tests)


# ------------------------------------------------------------------ closed forms


@pytest.mark.parametrize("seed", range(5))
def test_wilks_exact_F_and_direct_hotelling(seed):
    """One-sample test: F = ((1 − Λ)/Λ)·(n − p)/p and T² = n·z̄ᵀS⁻¹z̄ (direct solve)."""
    rng = np.random.default_rng(seed)
    n, p = 14, 5
    Z = rng.normal(size=(n, p)) + rng.normal(size=p) * 0.4
    r = hotelling_one_sample(Z)
    lam = r["wilks"]
    assert r["F"] == pytest.approx((1 - lam) / lam * (n - p) / p, rel=1e-12)
    zbar = Z.mean(0)
    S = np.cov(Z, rowvar=False)
    t2 = n * zbar @ np.linalg.solve(S, zbar)
    assert r["lambda"] * (n - 1) == pytest.approx(t2, rel=1e-10)
    assert r["p"] == pytest.approx(sps.f.sf(t2 * (n - p) / (p * (n - 1)), p, n - p), rel=1e-10)
    assert r["pillai"] == pytest.approx(1 - lam, rel=1e-12)
    assert r["partial_eta_sq"] == pytest.approx(1 - lam, rel=1e-12)
    assert r["hotelling"] == r["roy"] == pytest.approx(r["pillai"] / (1 - r["pillai"]))


def _spherical_Y(n: int, a: int, b: int, seed: int) -> np.ndarray:
    """Data whose sample covariance of orthonormal contrasts is exactly proportional to I:
    subject effects + cell means + residual columns orthonormal and orthogonal to 1_n."""
    rng = np.random.default_rng(seed)
    E = rng.normal(size=(n, a * b))
    E -= E.mean(0)
    q, _ = np.linalg.qr(E)
    Y = 3.0 * q + rng.normal(size=(n, 1)) * 5 + rng.normal(size=(1, a * b))
    return Y.reshape(n, a, b)


@pytest.mark.parametrize("n,a,b", [(12, 3, 3), (20, 4, 3), (12, 2, 5)])
def test_compound_symmetry_gives_epsilon_one(n, a, b):
    Y = _spherical_Y(n, a, b, seed=n)
    mats = effect_matrices(a, b)
    for key, M in mats.items():
        r = univariate_rm(transform_scores(Y, M))
        assert r["eps_gg"] == pytest.approx(1.0, abs=1e-12), key
        assert r["eps_hf"] == 1.0
        assert r["mauchly_W"] == pytest.approx(1.0, abs=1e-10)
        assert abs(r["mauchly_chi2"]) < 1e-8
        assert r["p_gg"] == pytest.approx(r["p"], rel=1e-9)


def test_gg_epsilon_closed_form_and_bounds():
    """GG ε = tr(S)²/(q·tr(S²)) and 1/q <= ε <= 1."""
    rng = np.random.default_rng(3)
    Z = rng.normal(size=(15, 4)) * np.array([1, 2, 3, 6])
    r = univariate_rm(Z)
    S = np.cov(Z, rowvar=False)
    assert r["eps_gg"] == pytest.approx(np.trace(S) ** 2 / (4 * np.trace(S @ S)), rel=1e-12)
    assert 0.25 <= r["eps_gg"] <= 1
    assert r["mauchly_W"] == pytest.approx(np.linalg.det(S) / (np.trace(S) / 4) ** 4, rel=1e-10)
    hf = (15 * 4 * r["eps_gg"] - 2) / (4 * (14 - 4 * r["eps_gg"]))
    assert r["eps_hf"] == pytest.approx(min(1.0, hf), rel=1e-12)


def test_bonferroni_capping_and_t_test():
    Y = random_Y(11, 16, 4, 3, 2)
    pw = pairwise_tests(tidy(Y), within=("A", "B"))
    m = {"A": 6, "B": 3}
    for fac, g in pw.groupby("factor"):
        np.testing.assert_allclose(g["p_bonf"], np.minimum(1.0, g["p_unc"] * m[fac]), rtol=1e-15)
    assert (pw["p_bonf"] <= 1).all() and (pw["p_bonf"] == 1).any()
    # scipy's paired t-test on the marginal means of A (levels 1 and 3, criterion c1)
    marg = Y[..., 1].mean(axis=2)
    res = sps.ttest_rel(marg[:, 0], marg[:, 2])
    row = pw[(pw["criterion"] == "c1") & (pw["factor"] == "A")].iloc[1]
    assert (row["level_a"], row["level_b"]) == (1.0, 3.0)
    assert row["t"] == pytest.approx(res.statistic, rel=1e-12)
    assert row["p_unc"] == pytest.approx(res.pvalue, rel=1e-10)
    half = sps.t.ppf(1 - 0.05 / (2 * 6), 15) * row["se"]
    assert row["ci_high"] - row["ci_low"] == pytest.approx(2 * half, rel=1e-12)


def test_univariate_matches_statsmodels_anovarm():
    from statsmodels.stats.anova import AnovaRM

    Y = random_Y(5, 13, 3, 4, 1)
    d = tidy(Y)
    ours = rm_anova(d, within=("A", "B")).set_index("effect")
    sm = AnovaRM(d, "rating", "subject", within=["A", "B"]).fit().anova_table
    for eff in ["A", "B", "A:B"]:
        assert ours.loc[eff, "F"] == pytest.approx(sm.loc[eff, "F Value"], rel=1e-10)
        assert ours.loc[eff, "p"] == pytest.approx(sm.loc[eff, "Pr > F"], rel=1e-8)
        assert ours.loc[eff, "df2"] == sm.loc[eff, "Den DF"]


def test_manova_not_estimable_says_so():
    Y = random_Y(1, 10, 3, 3, 3)  # interaction: 4 x 3 = 12 variables >= 10 subjects
    man = rm_manova(tidy(Y), within=("A", "B"))
    inter = man[man["effect"] == "A:B"]
    assert inter["p"].isna().all() and inter["F"].isna().all()
    assert inter["note"].str.contains("not estimable: 12 transformed variables >= 10").all()
    main = man[man["effect"] != "A:B"]
    assert main["p"].notna().all() and (main["note"] == "").all()


def test_manova_singular_covariance_says_so():
    Y = random_Y(2, 12, 3, 3, 2)
    Y[..., 1] = Y[..., 0] * 2 + 1  # second criterion is a copy: rank deficient
    man = rm_manova(tidy(Y), within=("A", "B"))
    assert man["p"].isna().all()
    assert man["note"].str.contains("singular").all()


@pytest.mark.parametrize("scale", [1e-6, 1e3, 1e5, 1e8])
def test_manova_does_not_depend_on_a_criterion_s_scale(scale):
    """Wilks' Λ is invariant to rescaling one criterion (review: at 1e5 times another's SD
    the rank test on the raw covariance eigenvalues made every effect NaN, "singular")."""
    Y = random_Y(3, 20, 3, 3, 2)
    base = rm_manova(tidy(Y), within=("A", "B"))
    Y2 = Y.copy()
    Y2[..., 1] *= scale
    man = rm_manova(tidy(Y2), within=("A", "B"))
    assert (man["note"] == "").all()
    np.testing.assert_allclose(man["value"], base["value"], rtol=1e-8)
    np.testing.assert_allclose(man["p"], base["p"], rtol=1e-7)


def test_manova_criterion_rated_alike_in_every_cell_is_singular_whatever_its_noise():
    """Diff review: a criterion every subject rates alike in every cell, up to the last bit
    ((base + x) - x), has contrast scores of rounding noise only; with the rank test on the
    correlation matrix noise against noise passed (F = 0.58, p finite). Its scores are
    noise relative to the ratings themselves and are dropped: the covariance is singular."""
    from psychodrive.stats.core import manova_effects

    rng = np.random.default_rng(5)
    n, a, b = 12, 3, 2
    Y = np.empty((n, a, b, 2))
    Y[..., 0] = rng.normal(size=(n, a, b))
    base = rng.uniform(1, 7, size=n)
    for i in range(a):
        for j in range(b):
            x = rng.uniform(0, 100, size=n)
            Y[:, i, j, 1] = (base + x) - x
    assert np.ptp(Y[..., 1].reshape(n, -1), axis=1).max() > 0.0  # noise, not exact
    out = manova_effects(Y)
    for r in out.values():
        assert int(r["status"]) == 2 and np.isnan(r["F"])


def test_anova_of_a_criterion_rated_alike_up_to_one_ulp_is_not_estimable():
    """Quick review: the MANOVA dropped such noise, the per-criterion ANOVA did not (F = 3.14,
    p = .10 from rounding noise): both scale the noise by the ratings themselves."""
    rng = np.random.default_rng(1)
    n, a, b, c = 12, 3, 2, 2
    Y = rng.normal(4, 1, (n, a, b, c))
    Y[..., 1] = 4.0 + rng.choice([-1, 0, 1], (n, a, b)) * np.spacing(4.0)
    r = rm_batch(Y)
    assert np.isnan(r["anova_p"][1]).all() and np.isfinite(r["anova_p"][0]).all()
    assert np.isnan(r["manova_p"]).all()  # a criterion with no variance: singular


def test_rm_batch_matches_per_study_tables():
    rng = np.random.default_rng(0)
    Y = np.clip(np.rint(rng.normal(3, 1.2, size=(4, 30, 3, 3, 3))), 1, 5)
    Y[..., 0] += np.array([0, 0.5, 1])[None, None, :, None]
    r = rm_batch(Y)
    assert r["manova_p"].shape == (4, 3) and r["anova_p"].shape == (4, 3, 3)
    assert r["pairwise_p_bonf_A"].shape == (4, 3, 3)
    for s in range(4):
        d = tidy(Y[s])
        man = rm_manova(d, within=("A", "B"))
        wil = man[man["statistic"] == "wilks"]["p"].to_numpy()
        np.testing.assert_allclose(r["manova_p"][s], wil, rtol=1e-10)
        an = rm_anova(d, within=("A", "B"))
        np.testing.assert_allclose(r["anova_p"][s].ravel(), an["p"], rtol=1e-10)
        np.testing.assert_allclose(r["anova_p_gg"][s].ravel(), an["p_gg"], rtol=1e-10)
        pw = pairwise_tests(d, within=("A", "B"))
        for fac in ("A", "B"):
            got = r[f"pairwise_p_bonf_{fac}"][s].ravel()
            np.testing.assert_allclose(got, pw[pw["factor"] == fac]["p_bonf"], rtol=1e-10)


# ------------------------------------------------------------------ invariances


def _assert_tables_equal(t1: pd.DataFrame, t2: pd.DataFrame, rtol: float = 1e-9):
    pd.testing.assert_frame_equal(
        t1.reset_index(drop=True), t2.reset_index(drop=True), rtol=rtol, atol=1e-12
    )


design = st.tuples(
    st.integers(0, 2**31 - 1),  # seed
    st.integers(4, 14),  # n
    st.integers(2, 4),  # a
    st.integers(2, 4),  # b
    st.integers(1, 3),  # c
    st.booleans(),  # integer ratings
)


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(design)
def test_invariant_to_row_order_and_subject_names(spec):
    seed, n, a, b, c, integer = spec
    Y = random_Y(seed, n, a, b, c, integer)
    d = tidy(Y)
    rng = np.random.default_rng(seed)
    shuffled = d.sample(frac=1.0, random_state=seed % 10_000).reset_index(drop=True)
    names = {f"s{i + 1}": f"P-{x:06d}" for i, x in enumerate(rng.permutation(999_999)[:n])}
    renamed = d.assign(subject=d["subject"].map(names))
    for fn in ALL:
        base = fn(d, within=("A", "B"))
        _assert_tables_equal(base, fn(shuffled, within=("A", "B")))
        _assert_tables_equal(base, fn(renamed, within=("A", "B")))


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(design)
@example((58638697, 10, 4, 2, 3, True))
def test_invariant_to_contrast_basis(spec):
    seed, n, a, b, c, integer = spec
    d = tidy(random_Y(seed, n, a, b, c, integer))
    for fn in (rm_anova, sphericity, rm_manova):
        # the MANOVA of a design with as many transformed variables as error df is
        # ill-conditioned (Wilks' lambda ~1e-6, F ~9e5 for n = 10, 4 x 2 levels, 3
        # criteria): the two bases agree to ~1e-8 there, not to 1e-9 (found by hypothesis)
        _assert_tables_equal(
            fn(d, within=("A", "B"), kind="helmert"),
            fn(d, within=("A", "B"), kind="polynomial"),
            rtol=1e-6 if fn is rm_manova else 1e-9,
        )


@settings(max_examples=20, deadline=None)
@given(design, st.floats(-50, 50), st.floats(0.1, 20))
def test_within_effects_invariant_to_subject_shift_and_scale(spec, shift, scale):
    """Adding a per-subject constant leaves every within-subject test unchanged;
    rescaling the ratings leaves F, p, ε and W unchanged."""
    seed, n, a, b, c, _ = spec
    Y = random_Y(seed, n, a, b, c)
    rng = np.random.default_rng(seed + 1)
    Y2 = scale * (Y + shift * rng.normal(size=(n, 1, 1, c)))
    r1, r2 = rm_batch(Y), rm_batch(Y2)
    for key in ("anova_F", "anova_p", "anova_eps_gg", "mauchly_W", "manova_p"):
        np.testing.assert_allclose(r1[key], r2[key], rtol=1e-6, atol=1e-10)


def test_orthonormal_contrasts():
    for k in range(2, 7):
        for kind in ("helmert", "polynomial"):
            C = orthonormal_contrasts(k, kind)
            np.testing.assert_allclose(C @ C.T, np.eye(k - 1), atol=1e-12)
            np.testing.assert_allclose(C.sum(axis=1), 0, atol=1e-12)
    with pytest.raises(ValueError):
        orthonormal_contrasts(1)


# ------------------------------------------------------------------ input handling


def test_constant_cell_gives_nan_with_warning():
    Y = random_Y(3, 8, 2, 2, 1, integer=True)
    Y[:, 0, 0, 0] = 3.0
    d = tidy(Y)
    d["profile"] = ((d["A"] - 1) * 2 + d["B"] / 10).astype(int)
    with pytest.warns(UserWarning, match="all ratings equal"):
        tab = normality(d)
    assert tab["W"].isna().sum() == 1 and tab["p"].isna().sum() == 1
    assert tab["W"].notna().sum() == 3


def test_missing_cells_listwise():
    Y = random_Y(4, 9, 3, 2, 2)
    d = tidy(Y)
    d.loc[(d["subject"] == "s4") & (d["A"] == 2.0) & (d["B"] == 20.0), "rating"] = np.nan
    d = d[~((d["subject"] == "s7") & (d["criterion"] == "c1"))]  # rows absent entirely
    rm = prepare_rm(d, within=("A", "B"))
    assert rm.n == 7 and rm.excluded == ("s4", "s7")
    assert "6 of 12 ratings missing" in rm.exclusion_reasons["s7"]
    keep = [s for s in range(9) if s not in (3, 6)]
    np.testing.assert_array_equal(rm.Y, Y[keep])
    an = rm_anova(d, within=("A", "B"))
    assert an.attrs["n"] == 7 and an.attrs["excluded"] == ["s4", "s7"]
    _assert_tables_equal(an, rm_anova(tidy(Y[keep]), within=("A", "B")))


def test_bad_inputs_name_row_and_column():
    d = tidy(random_Y(5, 5, 2, 2, 1))
    with pytest.raises(InputError, match="missing column 'rating'"):
        prepare_rm(d.drop(columns="rating"), within=("A", "B"))
    bad = d.copy()
    bad["rating"] = bad["rating"].astype(object)
    bad.loc[3, "rating"] = "five"
    with pytest.raises(InputError, match=r"row 4: column 'rating' = 'five'"):
        prepare_rm(bad, within=("A", "B"))
    bad["profile"] = 1
    for fn in (descriptives, normality):  # not silently dropped as missing
        with pytest.raises(InputError, match=r"row 4: column 'rating' = 'five'"):
            fn(bad)
    dup = pd.concat([d, d.iloc[[2]]], ignore_index=True)
    with pytest.raises(InputError, match=r"rows \[3, 21\]: duplicate rating for subject 's1'"):
        prepare_rm(dup, within=("A", "B"))
    with pytest.raises(InputError, match=r"A = 7 is not one of the levels \[1.0, 2.0, 3.0\]"):
        prepare_rm(
            d.assign(A=d["A"].replace(2.0, 7.0)), within=("A", "B"), levels={"A": (1.0, 2.0, 3.0)}
        )
    with pytest.raises(InputError, match="at least 2 are needed"):
        prepare_rm(d[d["subject"] == "s1"], within=("A", "B"))
    with pytest.raises(InputError, match="criterion 'c0' is not one of"):
        prepare_rm(d, within=("A", "B"), criteria=("comfort",))


def test_degenerate_constant_data_does_not_crash():
    Y = np.full((6, 3, 3, 2), 3.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no RuntimeWarnings leak either
        for fn in ALL:
            tab = fn(tidy(Y), within=("A", "B"))
            assert len(tab) > 0
    an = rm_anova(tidy(Y), within=("A", "B"))
    assert an["F"].isna().all() and an["p"].isna().all()


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    design,
    st.lists(st.tuples(st.integers(0, 13), st.integers(0, 47)), max_size=6),
    st.booleans(),
)
def test_random_missing_patterns_equal_complete_case_analysis(spec, holes, drop_rows):
    """Any pattern of missing ratings (empty cells or absent rows) excludes exactly the
    affected subjects, and the tables equal those of the complete-case data."""
    seed, n, a, b, c, integer = spec
    Y = random_Y(seed, n, a, b, c, integer)
    d = tidy(Y)
    cells = a * b * c
    hit = {(s % n, k % cells) for s, k in holes}
    if n - len({s for s, _ in hit}) < 2:
        return
    idx = [s * cells + k for s, k in sorted(hit)]
    if drop_rows:
        d = d.drop(index=idx)
    else:
        d.loc[idx, "rating"] = np.nan
    rm = prepare_rm(d, within=("A", "B"))
    bad = sorted({s for s, _ in hit})
    assert rm.excluded == tuple(f"s{s + 1}" for s in sorted(bad, key=lambda s: s + 1))
    keep = [s for s in range(n) if s not in bad]
    np.testing.assert_array_equal(rm.Y, Y[keep])
    for fn in (rm_anova, pairwise_tests):
        _assert_tables_equal(fn(d, within=("A", "B")), fn(tidy(Y[keep]), within=("A", "B")))


def test_docstring_examples_run():
    import doctest

    import psychodrive.edt
    import psychodrive.stats
    import psychodrive.stats.core

    for mod in (psychodrive.stats, psychodrive.stats.core, psychodrive.edt):
        res = doctest.testmod(mod, optionflags=doctest.NORMALIZE_WHITESPACE)
        assert res.failed == 0 and res.attempted > 0, mod.__name__


def test_mauchly_p_is_calibrated_under_sphericity():
    """Monte Carlo under H0 (spherical normal contrast scores, n = 8 subjects): Box's
    second-order p rejects at the nominal 5 % (SE 0.11 points with 40 000 samples); the
    plain chi2 tail, used before, rejects 6.2 % at q = 4 and at q = 5 (n = 10)."""
    from psychodrive.stats import core

    rng = np.random.default_rng(20261217)
    for n, q in ((8, 4), (10, 5)):
        Z = rng.standard_normal((40_000, n, q))
        D = Z - Z.mean(axis=1, keepdims=True)
        S = np.einsum("bni,bnj->bij", D, D) / (n - 1)
        r = core.sphericity_stats(S, n)
        plain = sps.chi2.sf(r["chi2"], q * (q + 1) / 2 - 1)
        assert abs((r["p"] < 0.05).mean() - 0.05) < 0.004, (n, q)
        assert (plain < 0.05).mean() > 0.057, (n, q)
        assert ((r["p"] >= plain) & (r["p"] <= 1.0)).all()
    # q = 2: the term vanishes
    assert core.mauchly_p(np.array([3.2]), 2, 9)[0] == pytest.approx(sps.chi2.sf(3.2, 2))


def test_huynh_feldt_of_two_subjects_is_undefined():
    """n = 2: ε_HF = (nqε − 2)/(q(n − 1 − qε)) is 0/0 (ε_GG = 1/q); it was reported as 1,
    so p_HF equalled the uncorrected p."""
    Y = np.array([[1.0, 2.0, 4.0], [2.0, 2.0, 5.0]])
    r = univariate_rm(Y @ orthonormal_contrasts(3).T)
    assert r["eps_gg"] == pytest.approx(0.5)
    assert np.isnan(r["eps_hf"]) and np.isnan(r["p_hf"])
    assert np.isfinite(r["p"]) and np.isfinite(r["p_gg"])
    # the signs of the 0/0's rounding noise gave -0.667 here (review finding), and any
    # sign for random pairs of subjects
    Y4 = np.array([[4.0, 3.0, 2.0, 2.0], [4.0, 3.0, 3.0, 2.0]])
    assert np.isnan(univariate_rm(Y4 @ orthonormal_contrasts(4).T)["eps_hf"])
    rng = np.random.default_rng(2)
    Z = rng.normal(size=(200, 2, 5))
    assert np.isnan(univariate_rm(Z)["eps_hf"]).all()


@settings(max_examples=60, deadline=None)
@given(
    st.integers(3, 30),
    st.lists(st.integers(1, 3), min_size=30, max_size=30),
    st.lists(st.integers(0, 2), min_size=3, max_size=3),
    st.lists(st.integers(0, 2), min_size=3, max_size=3),
    st.floats(0.1, 10),
)
def test_no_error_variance_gives_undefined_F_not_rounding_noise(n, base, pa, pb, scale):
    """Every subject rating the same additive pattern up to a shift leaves every effect
    without error. Rounding noise (~1e-31) divided by noise gave F(2,44) = 11.7, p < .001
    for an effect that is exactly absent, and F = 568 for the interaction (stats review).
    Now the error is exactly 0, F and p are NaN, an absent effect has SS 0, and MANOVA
    calls the covariance singular."""
    Y = scale * (
        np.asarray(base[:n], float)[:, None, None]
        + np.asarray(pa, float)[None, :, None]
        + np.asarray(pb, float)[None, None, :]
    )
    mats = effect_matrices(3, 3)
    for key, M in mats.items():
        r = univariate_rm(transform_scores(Y, M))
        assert r["ss_error"] == 0.0 and np.isnan(r["F"]) and np.isnan(r["p"]), key
        assert np.isnan(r["eps_gg"]) and np.isnan(r["mauchly_W"]), key
    assert univariate_rm(transform_scores(Y, mats["A:B"]))["ss"] == 0.0  # additive
    if len(set(pb)) == 1:  # no B effect at all
        assert univariate_rm(transform_scores(Y, mats["B"]))["ss"] == 0.0
    two = rm_batch(np.stack([Y, 2.0 * Y + 1.0], axis=-1))  # two criteria, neither with error
    assert np.isnan(two["manova_F"]).all() and np.isnan(two["anova_F"]).all()


def test_a_real_effect_beside_no_error_elsewhere_is_unchanged():
    """The noise floor only removes rounding noise: random data give the same F as the
    textbook sums of squares (relative 1e-12), even when one criterion of the batch has
    no error."""
    Y = random_Y(3, 12, 3, 3, 2)
    Y[..., 1] = np.arange(12)[:, None, None] + np.array([0.0, 1.0, 3.0])[None, :, None]
    r = rm_batch(Y)
    # textbook two-way RM ANOVA of criterion 0, effect A
    y = Y[..., 0]
    gm = y.mean()
    ma, ms_ = y.mean(axis=(0, 2)), y.mean(axis=(1, 2))
    msa = y.mean(axis=2)
    ss_a = 12 * 3 * ((ma - gm) ** 2).sum()
    ss_as = 3 * ((msa - ma[None, :] - ms_[:, None] + gm) ** 2).sum()
    F = (ss_a / 2) / (ss_as / 22)
    np.testing.assert_allclose(r["anova_F"][0, 0], F, rtol=1e-12)
    assert np.isnan(r["anova_F"][1]).all()  # criterion 1: no error in any effect


def _pair_and_effect_A(Y: np.ndarray):
    """The pairwise row of factor A's two levels and the RM ANOVA row of effect A."""
    df = tidy(Y)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        pw = pairwise_tests(df, within=("A", "B"))
        an = rm_anova(df, within=("A", "B"))
    return pw[pw["factor"] == "A"].iloc[0], an[an["effect"] == "A"].iloc[0]


@settings(max_examples=60, deadline=None)
@given(
    st.integers(2, 20),
    st.lists(st.integers(1, 5), min_size=40, max_size=40),
    st.integers(-3, 3),
    st.lists(st.integers(-1, 1), min_size=20, max_size=20),
    st.booleans(),
)
def test_pairwise_of_a_two_level_factor_is_its_anova(n, base, shift, noise, exact):
    """Two levels: the Bonferroni pairwise t is the RM ANOVA's test (t² = F, the same p),
    and both are undefined together where every subject's difference is the same (it was
    t = -inf, p = 0, a significant EDT, beside an undefined F; stats review)."""
    b = np.asarray(base[: 2 * n], float).reshape(n, 2)
    d = shift + (0.0 if exact else np.asarray(noise[:n], float))
    Y = np.stack([b, b + np.asarray(d, float)[..., None] * np.ones((n, 2))], axis=1)[..., None]
    row, f = _pair_and_effect_A(Y)
    diffs = Y[:, 1, :, 0].mean(axis=1) - Y[:, 0, :, 0].mean(axis=1)
    if np.ptp(diffs) == 0.0:
        assert np.isnan(row["t"]) and np.isnan(row["p_unc"]) and np.isnan(row["p_bonf"])
        assert np.isnan(f["F"]) and row["se"] == 0.0
        assert row["ci_low"] == row["ci_high"] == row["mean_diff"]
    else:
        assert row["t"] ** 2 == pytest.approx(f["F"], rel=1e-9)
        assert row["p_unc"] == pytest.approx(f["p"], rel=1e-9, abs=1e-300)


def test_pairwise_difference_at_rounding_noise_is_no_difference():
    """Each subject's level-2 cells are its level-1 cells in reverse order, so the marginal
    means are equal up to rounding: the difference 7.8e-16 gave t = 7.0, p_bonf = .0002
    beside the ANOVA's undefined F (diff review). It is 0 now, and undefined."""
    # seven subjects whose reversal leaves the same noise difference, one with none
    rng = np.random.default_rng(2)
    noisy: list[np.ndarray] = []
    exact: list[np.ndarray] = []
    d0 = None
    while len(noisy) < 7 or not exact:
        v = np.round(rng.uniform(1, 5, size=3), 1)
        d = v.mean() - v[::-1].mean()
        if d == 0.0 and not exact:
            exact.append(v)
        elif d != 0.0 and len(noisy) < 7 and (d0 is None or d == d0):
            d0 = d
            noisy.append(v)
    cells = np.array(noisy + exact)
    Y = np.stack([cells, cells[:, ::-1]], axis=1)[..., None]  # (n, 2 levels of A, 3 of B, 1)
    row, f = _pair_and_effect_A(Y)
    assert row["mean_diff"] == 0.0 and np.isnan(row["p_bonf"])
    assert np.isnan(f["F"])
