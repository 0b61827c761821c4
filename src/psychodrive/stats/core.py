"""Vectorised array core of the two-factor repeated-measures analysis.

Everything here works on plain arrays of complete data (no missing cells):

* ``Y`` of shape ``(..., n, a, b)`` — one criterion, any leading batch axes
  (criteria, simulated studies, ...), ``n`` subjects, ``a`` levels of factor A and
  ``b`` levels of factor B; or
* ``Y`` of shape ``(..., n, a, b, c)`` — ``c`` criteria on the last axis (the
  doubly-multivariate MANOVA and :func:`rm_batch`).

The statistics are those of SPSS *GLM Repeated Measures* (and R's
``car::Anova(..., idata, idesign, type = 3)``) for a one-group, fully within-subject
design. Each within effect ``E`` (A, B, A:B) is tested on the subject scores
transformed by orthonormal contrasts ``M_E`` (``q × ab``, rows orthonormal and
orthogonal to the constant): main effect A uses ``C_A ⊗ 1_b/√b`` (average over B,
then ``a − 1`` contrasts), the interaction the product contrasts ``C_A ⊗ C_B``.
All results are invariant to the choice of orthonormal basis (Helmert or
polynomial), which the tests check.

No loop over subjects; linear algebra is batched (``einsum``, ``eigvalsh``,
``eigh``). The per-study DataFrame functions of :mod:`psychodrive.stats.tables`
and the Monte-Carlo planner (:func:`rm_batch`) both call this module.

References
----------
Mauchly, J. W. (1940). Significance test for sphericity of a normal n-variate
distribution. Ann. Math. Stat. 11, 204–209.
Greenhouse, S. W. & Geisser, S. (1959). On methods in the analysis of profile data.
Psychometrika 24, 95–112.
Huynh, H. & Feldt, L. S. (1976). Estimation of the Box correction for degrees of
freedom from sample data in randomized block and split-plot designs. J. Educ.
Stat. 1, 69–82.
O'Brien, R. G. & Kaiser, M. K. (1985). MANOVA method for analyzing repeated
measures designs: an extensive primer. Psychol. Bull. 97, 316–333.
"""

from __future__ import annotations

from itertools import combinations

import numpy as np
from scipy import special

__all__ = [
    "EFFECT_KEYS",
    "orthonormal_contrasts",
    "effect_matrices",
    "transform_scores",
    "univariate_rm",
    "sphericity_stats",
    "hotelling_one_sample",
    "manova_effects",
    "pairwise_marginal",
    "level_pairs",
    "rm_batch",
]

#: Keys of the three within effects, in table order.
EFFECT_KEYS: tuple[str, str, str] = ("A", "B", "A:B")

_RTOL_RANK = 1e-10  # eigenvalues below this fraction of the largest count as zero
#: contrast scores below this fraction of the largest centred rating are rounding noise
#: (a contrast of an exactly flat pattern comes out ~1e-16, not 0)
_RTOL_SCORE = 1e-12
#: a sum of squares below this fraction of the total (effect + error) is rounding noise
_RTOL_SS = 1e-20


def _noise_scale(centred: np.ndarray, raw: np.ndarray, axis: tuple[int, ...]) -> np.ndarray:
    """What contrast scores are rounding noise of: the larger of the centred and the raw
    ratings' magnitudes over ``axis`` (a criterion every subject rates alike up to the last
    bit has centred values of noise only, and noise against noise passed; review)."""
    return np.maximum(np.abs(centred).max(axis=axis), np.abs(raw).max(axis=axis))


def _drop_noise(Z: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """``Z`` with the entries at rounding-noise level of ``scale`` set to exactly 0."""
    return np.where(np.abs(Z) <= _RTOL_SCORE * scale, 0.0, Z)


def _f_sf(f: np.ndarray, d1: np.ndarray, d2: np.ndarray) -> np.ndarray:
    """Upper tail of the F distribution, NaN-safe and broadcasting (``scipy.special.fdtrc``)."""
    f = np.asarray(f, dtype=float)
    d1 = np.broadcast_to(np.asarray(d1, dtype=float), f.shape)
    d2 = np.broadcast_to(np.asarray(d2, dtype=float), f.shape)
    ok = np.isfinite(f) & (d1 > 0) & (d2 > 0)
    out = np.full(f.shape, np.nan)
    out[ok] = special.fdtrc(d1[ok], d2[ok], np.maximum(f[ok], 0.0))
    inf = np.isposinf(f) & (d1 > 0) & (d2 > 0)
    out[inf] = 0.0
    return out


def _chi2_sf(x: np.ndarray, df: np.ndarray) -> np.ndarray:
    x = np.asarray(x, dtype=float)
    df = np.broadcast_to(np.asarray(df, dtype=float), x.shape)
    out = np.full(x.shape, np.nan)
    ok = np.isfinite(x) & (df > 0)
    out[ok] = special.chdtrc(df[ok], np.maximum(x[ok], 0.0))
    out[np.isposinf(x) & (df > 0)] = 0.0
    return out


def _t_sf2(t: np.ndarray, df: np.ndarray) -> np.ndarray:
    """Two-sided p of Student's t (NaN for NaN t; 0 for infinite t)."""
    t = np.asarray(t, dtype=float)
    df = np.broadcast_to(np.asarray(df, dtype=float), t.shape)
    out = np.full(t.shape, np.nan)
    ok = ~np.isnan(t) & (df > 0)
    out[ok] = 2.0 * special.stdtr(df[ok], -np.abs(t[ok]))
    return out


def orthonormal_contrasts(k: int, kind: str = "polynomial") -> np.ndarray:
    """Orthonormal contrast matrix for a factor with ``k`` levels.

    Parameters
    ----------
    k : int
        Number of levels (>= 2).
    kind : {"polynomial", "helmert"}
        ``"polynomial"``: orthogonal polynomials in the level index (SPSS's default
        ``POLYNOMIAL`` transformation); ``"helmert"``: normalised Helmert contrasts
        (level i against the mean of the earlier levels).

    Returns
    -------
    numpy.ndarray
        Shape ``(k - 1, k)``; rows orthonormal and orthogonal to ``1_k``.
    """
    if k < 2:
        raise ValueError(f"a factor needs at least 2 levels, got {k}")
    if kind == "helmert":
        c = np.zeros((k - 1, k))
        for i in range(1, k):
            c[i - 1, :i] = 1.0
            c[i - 1, i] = -float(i)
            c[i - 1] /= np.sqrt(i * (i + 1.0))
        return c
    if kind == "polynomial":
        x = np.arange(k, dtype=float) - (k - 1) / 2.0
        v = np.vander(x, k, increasing=True)  # 1, x, x^2, ...
        q, r = np.linalg.qr(v)
        q = q * np.sign(np.diag(r))  # fixed sign: increasing linear trend positive
        return q[:, 1:].T.copy()
    raise ValueError(f"unknown contrast kind {kind!r}; expected 'polynomial' or 'helmert'")


def effect_matrices(a: int, b: int, kind: str = "polynomial") -> dict[str, np.ndarray]:
    """Orthonormal transformation matrices of the within effects of an ``a × b`` design.

    Parameters
    ----------
    a, b : int
        Levels of factor A and factor B (>= 2 each).
    kind : {"polynomial", "helmert"}
        Contrast family, see :func:`orthonormal_contrasts`.

    Returns
    -------
    dict
        ``{"A": (a-1, a*b), "B": (b-1, a*b), "A:B": ((a-1)(b-1), a*b)}``, acting on
        the cell vector flattened in C order (index ``i*b + j`` for A level ``i``, B
        level ``j``).
    """
    ca = orthonormal_contrasts(a, kind)
    cb = orthonormal_contrasts(b, kind)
    ua = np.full((1, a), 1.0 / np.sqrt(a))
    ub = np.full((1, b), 1.0 / np.sqrt(b))
    return {"A": np.kron(ca, ub), "B": np.kron(ua, cb), "A:B": np.kron(ca, cb)}


def transform_scores(Y: np.ndarray, M: np.ndarray) -> np.ndarray:
    """Contrast scores ``Z = Y_flat @ M.T``.

    Parameters
    ----------
    Y : numpy.ndarray
        Shape ``(..., n, a, b)``.
    M : numpy.ndarray
        Shape ``(q, a*b)``.

    Returns
    -------
    numpy.ndarray
        Shape ``(..., n, q)``.
    """
    Y = np.asarray(Y, dtype=float)
    flat = Y.reshape(*Y.shape[:-2], Y.shape[-2] * Y.shape[-1])
    # the contrasts are orthogonal to 1: centring each subject first changes nothing
    # mathematically but makes within-subject-constant data give exact zeros
    flat = flat - flat.mean(axis=-1, keepdims=True)
    # a contrast of a pattern that is exactly flat along it is 0, not 1e-16: rounding noise
    # divided by rounding noise gave "significant" F tests (stats review)
    scale = _noise_scale(flat, Y.reshape(flat.shape), (-2, -1))[..., None, None]
    return _drop_noise(np.einsum("...k,qk->...q", flat, M), scale)


def _centred_cov(Z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean ``(..., q)`` and covariance ``(..., q, q)`` (ddof 1) over the subject axis -2."""
    n = Z.shape[-2]
    zbar = Z.mean(axis=-2)
    D = Z - zbar[..., None, :]
    S = np.einsum("...ni,...nj->...ij", D, D) / (n - 1)
    return zbar, S


def sphericity_stats(S: np.ndarray, n: int) -> dict[str, np.ndarray]:
    """Mauchly's test and the epsilon corrections from the contrast covariance.

    Parameters
    ----------
    S : numpy.ndarray
        Covariance matrices of the orthonormal contrast scores, shape ``(..., q, q)``.
    n : int
        Number of subjects.

    Returns
    -------
    dict
        ``W`` (Mauchly's W), ``chi2`` (``−((n−1) − (2q²+q+2)/(6q))·ln W``), ``df``
        (``q(q+1)/2 − 1``), ``p`` (χ² upper tail with Box's second-order term, as SPSS and
        R's ``mauchly.test``; see :func:`mauchly_p`), ``eps_gg`` (Greenhouse–Geisser), ``eps_hf``
        (Huynh–Feldt 1976, one group, capped at 1; NaN where its formula is 0/0, n = 2), ``eps_lb`` (``1/q``). For
        ``q = 1``: ``W = 1``, ``chi2 = 0``, ``df = 0``, ``p = NaN``, all ε = 1.
        Degenerate data (all contrast scores constant) give NaN; a singular ``S``
        gives ``W = 0`` (``chi2 = inf``, ``p = 0``), or ``chi2 = p = NaN`` when
        ``n − 1 < q`` (singular by construction, test undefined).
    """
    S = np.asarray(S, dtype=float)
    q = S.shape[-1]
    lam = np.linalg.eigvalsh(S)
    # round-off eigenvalues of a rank-deficient S are exact zeros (W = 0)
    lam = np.where(lam > _RTOL_RANK * lam[..., -1:], lam, 0.0)
    tr = lam.sum(axis=-1)
    tr2 = (lam**2).sum(axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        eps_gg = tr**2 / (q * tr2)
        lnw = np.log(lam).sum(axis=-1) - q * np.log(tr / q)
        num = n * q * eps_gg - 2.0
        den = q * (n - 1 - q * eps_gg)
        # den <= 0 (few subjects): the estimate exceeds every bound and is capped at 1;
        # n = 2 makes it 0/0 (ε_GG = 1/q), whose rounding noise gave any sign: undefined
        eps_hf = np.where(den > 0, num / den, np.inf)
        if n <= 2:
            eps_hf = np.full_like(eps_gg, np.nan)
    eps_hf = np.where(np.isnan(eps_gg), np.nan, np.minimum(eps_hf, 1.0))
    df = q * (q + 1) / 2.0 - 1.0
    if q == 1:
        shape = S.shape[:-2]
        ok = tr > 0
        one = np.where(ok, 1.0, np.nan)
        return {
            "W": one,
            "chi2": np.where(ok, 0.0, np.nan),
            "df": np.zeros(shape),
            "p": np.full(shape, np.nan),
            "eps_gg": one,
            "eps_hf": one,
            "eps_lb": one,
        }
    with np.errstate(invalid="ignore"):
        W = np.exp(lnw)
        factor = (n - 1) - (2.0 * q * q + q + 2.0) / (6.0 * q)
        chi2 = -factor * lnw
    bad = ~(tr > 0)
    W = np.where(bad, np.nan, W)
    # n - 1 < q: S is singular by construction and the test is undefined
    chi2 = np.where(bad | (n - 1 < q), np.nan, chi2)
    return {
        "W": W,
        "chi2": chi2,
        "df": np.full(W.shape, df),
        "p": mauchly_p(chi2, q, n),
        "eps_gg": eps_gg,
        "eps_hf": eps_hf,
        "eps_lb": np.where(bad, np.nan, 1.0 / q),
    }


def mauchly_p(chi2: np.ndarray | float, q: int, n: int) -> np.ndarray:
    """Significance of Mauchly's test with the second-order term of Box (1949).

    ``p = P₁ + ω₂ (P₂ − P₁)`` with ``P₁ = P(χ²_f > x)``, ``P₂ = P(χ²_{f+4} > x)``,
    ``f = q(q+1)/2 − 1``, ``ρ = 1 − (2q²+q+2)/(6q(n−1))`` and
    ``ω₂ = (q+2)(q−1)(q−2)(2q³+6q²+3q+2) / (288 q² (n−1)² ρ²)`` (Box 1949, Biometrika
    36; the p of R's ``mauchly.test``). SPSS prints this p: Field's Bushtucker data
    (q = 3, χ²(5) = 11.41) give .047 in his SPSS output, the plain χ² tail .044. ``ω₂``
    vanishes for ``q = 2``.

    Parameters
    ----------
    chi2 : numpy.ndarray or float
        Mauchly's χ² statistic ``−(n−1)ρ ln W`` (dimensionless); NaN stays NaN.
    q : int
        Number of orthonormal contrasts of the effect (levels − 1).
    n : int
        Number of subjects.

    Returns
    -------
    numpy.ndarray
        The p-value, clipped to [0, 1] (the expansion can pass 1 at very small n).
    """
    x = np.asarray(chi2, dtype=float)
    f = q * (q + 1) / 2.0 - 1.0
    p1 = _chi2_sf(x, f)
    if q < 3:
        return p1
    rho = 1.0 - (2.0 * q * q + q + 2.0) / (6.0 * q * (n - 1))
    w2 = (
        (q + 2.0)
        * (q - 1.0)
        * (q - 2.0)
        * (2.0 * q**3 + 6.0 * q * q + 3.0 * q + 2.0)
        / (288.0 * q * q * (n - 1.0) ** 2 * rho * rho)
    )
    p2 = _chi2_sf(x, f + 4.0)
    return np.clip(p1 + w2 * (p2 - p1), 0.0, 1.0)


def univariate_rm(Z: np.ndarray) -> dict[str, np.ndarray]:
    """Univariate RM F test of one within effect from its orthonormal contrast scores.

    Parameters
    ----------
    Z : numpy.ndarray
        Contrast scores, shape ``(..., n, q)`` (see :func:`transform_scores`).

    Returns
    -------
    dict
        ``ss`` (effect sum of squares ``n·‖z̄‖²``), ``ss_error`` (``Σ‖z − z̄‖²``),
        ``df1 = q``, ``df2 = q(n−1)``, ``ms``, ``F``, ``p``, ``p_gg``, ``p_hf``
        (``F`` on ε-scaled degrees of freedom; ``F`` is NaN where ``ss_error`` is 0,
        every subject showing the same pattern), ``partial_eta_sq`` and the
        sphericity statistics of :func:`sphericity_stats` (keys prefixed
        ``mauchly_`` for ``W``, ``chi2``, ``df``, ``p``).
    """
    Z = np.asarray(Z, dtype=float)
    n, q = Z.shape[-2], Z.shape[-1]
    zbar, S = _centred_cov(Z)
    ss = n * (zbar**2).sum(axis=-1)
    ss_err = (n - 1) * np.trace(S, axis1=-2, axis2=-1)
    # either sum at rounding-noise level of the other is 0: an effect whose every subject
    # shows the same pattern has no error, not an error of 1e-31 (stats review)
    total = ss + ss_err
    ss = np.where(ss <= _RTOL_SS * total, 0.0, ss)
    no_error = ss_err <= _RTOL_SS * total
    ss_err = np.where(no_error, 0.0, ss_err)
    S = np.where(no_error[..., None, None], 0.0, S)
    df1 = float(q)
    df2 = float(q * (n - 1))
    with np.errstate(divide="ignore", invalid="ignore"):
        ms = ss / df1
        # no error variance: F is undefined (SPSS leaves F and Sig. empty)
        F = np.where(no_error, np.nan, ms / (ss_err / df2))
        eta = ss / (ss + ss_err)
    sph = sphericity_stats(S, n)
    return {
        "ss": ss,
        "ss_error": ss_err,
        "df1": np.full(ss.shape, df1),
        "df2": np.full(ss.shape, df2),
        "ms": ms,
        "F": F,
        "p": _f_sf(F, df1, df2),
        "p_gg": _f_sf(F, df1 * sph["eps_gg"], df2 * sph["eps_gg"]),
        "p_hf": _f_sf(F, df1 * sph["eps_hf"], df2 * sph["eps_hf"]),
        "eps_gg": sph["eps_gg"],
        "eps_hf": sph["eps_hf"],
        "eps_lb": sph["eps_lb"],
        "partial_eta_sq": eta,
        "mauchly_W": sph["W"],
        "mauchly_chi2": sph["chi2"],
        "mauchly_df": sph["df"],
        "mauchly_p": sph["p"],
    }


def hotelling_one_sample(Z: np.ndarray) -> dict[str, np.ndarray]:
    """One-sample Hotelling test of ``E[z] = 0`` with all four multivariate statistics.

    With one hypothesis degree of freedom ``HE⁻¹`` has a single non-zero eigenvalue
    ``λ = T²/(n−1)``, so Pillai's trace ``λ/(1+λ)``, Wilks' Λ ``1/(1+λ)``,
    Hotelling–Lawley's trace ``λ`` and Roy's largest root ``λ`` share the exact
    ``F = λ(n−p)/p`` on ``(p, n−p)`` degrees of freedom, and SPSS's partial η² is
    ``λ/(1+λ)`` for all four.

    Parameters
    ----------
    Z : numpy.ndarray
        Scores, shape ``(..., n, p)``.

    Returns
    -------
    dict
        ``lambda``, ``pillai``, ``wilks``, ``hotelling``, ``roy``, ``F``, ``df1``,
        ``df2``, ``p``, ``partial_eta_sq`` (arrays of the batch shape) and
        ``status`` (int array: 0 ok, 1 not estimable because ``p >= n``, 2 singular
        covariance). Non-estimable entries are NaN.
    """
    Z = np.asarray(Z, dtype=float)
    n, p = Z.shape[-2], Z.shape[-1]
    shape = Z.shape[:-2]
    status = np.zeros(shape, dtype=int)
    nan = np.full(shape, np.nan)
    if p >= n:
        status[...] = 1
        return {
            "lambda": nan,
            "pillai": nan,
            "wilks": nan,
            "hotelling": nan,
            "roy": nan,
            "F": nan,
            "df1": np.full(shape, float(p)),
            "df2": nan,  # n - p <= 0: no error degrees of freedom (it showed F(12, -2))
            "p": nan,
            "partial_eta_sq": nan,
            "status": status,
        }
    zbar, S = _centred_cov(Z)
    # T^2 does not depend on each variable's scale: decompose the correlation matrix, so
    # that the rank test does too (on the covariance a variable 1e5 times another's SD made
    # every effect "singular"; review)
    var = np.diagonal(S, axis1=-2, axis2=-1)
    # a variance of rounding noise only (every subject the same score) is zero
    var_ok = var > _RTOL_SS * (Z**2).mean(axis=-2)
    d = np.sqrt(np.where(var_ok, var, 1.0))
    R = S / (d[..., :, None] * d[..., None, :])
    w, V = np.linalg.eigh(R)
    proj = np.einsum("...ji,...j->...i", V, zbar / d)
    wmax = w[..., -1:]
    good = w > _RTOL_RANK * np.maximum(wmax, np.finfo(float).tiny)
    singular = ~good.all(axis=-1) | ~var_ok.all(axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        t2 = n * np.where(good, proj**2 / np.where(good, w, 1.0), 0.0).sum(axis=-1)
    t2 = np.where(singular, np.nan, t2)
    status = np.where(singular, 2, status)
    lam = t2 / (n - 1)
    F = lam * (n - p) / p
    return {
        "lambda": lam,
        "pillai": lam / (1.0 + lam),
        "wilks": 1.0 / (1.0 + lam),
        "hotelling": lam,
        "roy": lam,
        "F": F,
        "df1": np.full(shape, float(p)),
        "df2": np.full(shape, float(n - p)),
        "p": _f_sf(F, p, n - p),
        "partial_eta_sq": lam / (1.0 + lam),
        "status": status,
    }


def manova_effects(Y: np.ndarray, kind: str = "polynomial") -> dict[str, dict[str, np.ndarray]]:
    """Doubly-multivariate RM MANOVA of every within effect.

    Each criterion's subject scores are transformed with the effect's orthonormal
    contrasts; the ``q·c`` transformed variables are stacked and their mean vector is
    tested against zero (:func:`hotelling_one_sample`).

    Parameters
    ----------
    Y : numpy.ndarray
        Shape ``(..., n, a, b, c)``.
    kind : {"polynomial", "helmert"}
        Contrast family (results do not depend on it).

    Returns
    -------
    dict
        Effect key (``"A"``, ``"B"``, ``"A:B"``) → result of
        :func:`hotelling_one_sample`.
    """
    Y = np.asarray(Y, dtype=float)
    a, b, c = Y.shape[-3:]
    mats = effect_matrices(a, b, kind)
    out = {}
    for key in EFFECT_KEYS:
        M = mats[key]
        # (..., n, a, b, c) -> (..., n, q, c) -> (..., n, q*c)
        Yc = Y - Y.mean(axis=(-3, -2), keepdims=True)  # see transform_scores
        Z = np.einsum("...ijc,qij->...qc", Yc, M.reshape(M.shape[0], a, b))
        scale = _noise_scale(Yc, Y, (-4, -3, -2))  # per criterion
        Z = _drop_noise(Z, scale[..., None, None, :])
        Z = Z.reshape(*Z.shape[:-2], Z.shape[-2] * Z.shape[-1])
        out[key] = hotelling_one_sample(Z)
    return out


def level_pairs(k: int) -> np.ndarray:
    """All level-index pairs ``(i, j)``, ``i < j``, in lexicographic order, shape ``(k(k-1)/2, 2)``."""
    return np.array(list(combinations(range(k), 2)), dtype=int).reshape(-1, 2)


def pairwise_marginal(M: np.ndarray, alpha: float = 0.05) -> dict[str, np.ndarray]:
    """Bonferroni pairwise comparisons of marginal means (SPSS ``EMMEANS … ADJ(BONFERRONI)``).

    Parameters
    ----------
    M : numpy.ndarray
        Each subject's marginal means over the levels of one factor (averaged over
        the other factor), shape ``(..., n, k)``.
    alpha : float
        Family-wise level of the confidence intervals.

    Returns
    -------
    dict
        ``pairs`` ``(m, 2)`` level indices and, each of shape ``(..., m)``:
        ``mean_diff`` (level i minus level j), ``se``, ``t``, ``df`` (``n−1``),
        ``p_unc``, ``p_bonf`` (``min(1, m·p)``), ``ci_low``, ``ci_high``
        (Bonferroni-adjusted: ``± t_{1−α/(2m), n−1}·se``). Where every subject's
        difference is the same (``se`` 0) ``t`` and the p-values are NaN, as the RM
        ANOVA's ``F`` is where its error sum of squares is 0.
    """
    M = np.asarray(M, dtype=float)
    n, k = M.shape[-2], M.shape[-1]
    pairs = level_pairs(k)
    m = len(pairs)
    D = M[..., pairs[:, 0]] - M[..., pairs[:, 1]]
    # differences at rounding noise of the means themselves are 0, as the ANOVA's contrast
    # scores are (7.8e-16 gave t = 7.0, p_bonf = .0002 beside an undefined F; review)
    D = _drop_noise(D, np.abs(M).max(axis=(-2, -1))[..., None, None])
    mean = D.mean(axis=-2)
    # every subject's difference the same (up to rounding noise, the rule of rm_anova's
    # error sum of squares): no error variance, t and p undefined as the two-level ANOVA's
    # F is (it was t = -inf, p = 0 beside an undefined F; stats review)
    ss_err = ((D - mean[..., None, :]) ** 2).sum(axis=-2)
    no_error = ss_err <= _RTOL_SS * (D**2).sum(axis=-2)
    sd = np.where(no_error, 0.0, D.std(axis=-2, ddof=1))
    se = sd / np.sqrt(n)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(no_error, np.nan, mean / se)
    df = float(n - 1)
    p = _t_sf2(t, df)
    tcrit = -special.stdtrit(df, alpha / (2.0 * m)) if df > 0 else np.nan
    return {
        "pairs": pairs,
        "mean_diff": mean,
        "se": se,
        "t": t,
        "df": np.full(mean.shape, df),
        "p_unc": p,
        "p_bonf": np.minimum(1.0, p * m),
        "ci_low": mean - tcrit * se,
        "ci_high": mean + tcrit * se,
    }


def rm_batch(Y: np.ndarray, alpha: float = 0.05, kind: str = "polynomial") -> dict[str, np.ndarray]:
    """All RM test results for many complete studies at once (Monte-Carlo planner).

    Parameters
    ----------
    Y : numpy.ndarray
        Ratings, shape ``(..., n, a, b, c)``: any leading batch axes (e.g. simulated
        studies ``S``), ``n`` subjects, ``a``/``b`` levels of factors A/B, ``c``
        criteria. No missing values (listwise exclusion happens before).
    alpha : float
        Level of the Bonferroni confidence intervals (p-values do not depend on it).
    kind : {"polynomial", "helmert"}
        Contrast family (results do not depend on it).

    Returns
    -------
    dict of numpy.ndarray
        With ``B...`` the batch shape and effects ordered ``("A", "B", "A:B")``:

        * ``effects`` — ``np.array(["A", "B", "A:B"])``.
        * ``manova_p``, ``manova_F``, ``manova_wilks``, ``manova_df1``,
          ``manova_df2`` — ``(B..., 3)``; NaN where not estimable (``q·c >= n``
          or singular covariance).
        * ``anova_F``, ``anova_p``, ``anova_p_gg``, ``anova_p_hf``,
          ``anova_eps_gg``, ``anova_eps_hf``, ``anova_partial_eta_sq`` —
          ``(B..., c, 3)``.
        * ``mauchly_W``, ``mauchly_p`` — ``(B..., c, 3)``.
        * ``pairs_A`` ``(a(a-1)/2, 2)``, ``pairs_B`` ``(b(b-1)/2, 2)`` — level-index
          pairs ``(i, j)``, ``i < j``.
        * ``pairwise_p_bonf_A`` ``(B..., c, a(a-1)/2)``, ``pairwise_p_bonf_B``
          ``(B..., c, b(b-1)/2)``, ``pairwise_diff_A``, ``pairwise_diff_B`` (mean
          of level i minus level j), same shapes.

    Examples
    --------
    >>> rng = np.random.default_rng(1)
    >>> Y = rng.integers(1, 6, size=(1000, 30, 3, 3, 3)).astype(float)
    >>> r = rm_batch(Y)
    >>> r["manova_p"].shape, r["anova_p"].shape, r["pairwise_p_bonf_A"].shape
    ((1000, 3), (1000, 3, 3), (1000, 3, 3))
    """
    Y = np.asarray(Y, dtype=float)
    if Y.ndim < 4:
        raise ValueError(f"Y must have shape (..., n, a, b, c); got {Y.shape}")
    a, b, c = Y.shape[-3:]
    mats = effect_matrices(a, b, kind)
    Yc = np.moveaxis(Y, -1, -4)  # (..., c, n, a, b)
    uni = {key: univariate_rm(transform_scores(Yc, mats[key])) for key in EFFECT_KEYS}
    man = manova_effects(Y, kind)
    out: dict[str, np.ndarray] = {"effects": np.array(EFFECT_KEYS)}
    for name, src in (
        ("manova_p", "p"),
        ("manova_F", "F"),
        ("manova_wilks", "wilks"),
        ("manova_df1", "df1"),
        ("manova_df2", "df2"),
    ):
        out[name] = np.stack([man[k][src] for k in EFFECT_KEYS], axis=-1)
    for name, src in (
        ("anova_F", "F"),
        ("anova_p", "p"),
        ("anova_p_gg", "p_gg"),
        ("anova_p_hf", "p_hf"),
        ("anova_eps_gg", "eps_gg"),
        ("anova_eps_hf", "eps_hf"),
        ("anova_partial_eta_sq", "partial_eta_sq"),
        ("mauchly_W", "mauchly_W"),
        ("mauchly_p", "mauchly_p"),
    ):
        out[name] = np.stack([uni[k][src] for k in EFFECT_KEYS], axis=-1)
    for fac, axis in (("A", -1), ("B", -2)):
        marg = Yc.mean(axis=axis)  # (..., c, n, k)
        pw = pairwise_marginal(marg, alpha)
        out[f"pairs_{fac}"] = pw["pairs"]
        out[f"pairwise_p_bonf_{fac}"] = pw["p_bonf"]
        out[f"pairwise_diff_{fac}"] = pw["mean_diff"]
    return out
