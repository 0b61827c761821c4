"""Study 1 validation profiles: counts of high ratings give exactly Table 3.8's percentages."""

from __future__ import annotations

import pytest

from _paths import PUBLISHED, STUDIES
from psychodrive.study import load_study

TABLE = PUBLISHED["study1"]["table_3_8_validation"]["profiles"]
#: Subjects per profile that fit the printed percentages (the printed 28, 30, 7 do not).
N_FITTING = {1: 28, 2: 28, 3: 30}


@pytest.fixture(scope="module")
def responses():
    st = load_study(STUDIES / "study1_validation")
    assert st.synthetic is True
    return st, st.load_responses()


@pytest.mark.parametrize("pid", [1, 2, 3])
def test_profile_levels_match_table_3_7(responses, pid):
    st, _ = responses
    prof = {p.id: p for p in st.profiles}[pid]
    ref = TABLE[pid - 1]
    assert prof.levels["mean_jerk"] == ref["mean_jerk_mps3"]
    assert prof.levels["max_acceleration"] == ref["max_acceleration_mps2"]


@pytest.mark.parametrize("pid", [1, 2, 3])
@pytest.mark.parametrize("criterion", ["sportiness", "jerkiness", "comfort"])
def test_experimental_percentages_exact(responses, pid, criterion):
    st, df = responses
    sub = df[(df["profile"] == pid) & (df["criterion"] == criterion)].dropna(subset=["rating"])
    assert len(sub) == N_FITTING[pid]
    high = sub["rating"].isin(st.scale.high).sum()
    pct = round(100.0 * high / len(sub), 1)
    assert pct == TABLE[pid - 1]["experiment_pct"][criterion]


def test_printed_counts_cannot_give_printed_percentages():
    """Why n = 28, 28, 30: with the printed n some printed percentages are no k/n."""
    bad = []
    for prof in TABLE:
        n = prof["subjects"]
        for pct in prof["experiment_pct"].values():
            if all(round(100.0 * k / n, 1) != pct for k in range(n + 1)):
                bad.append((n, pct))
    assert (7, 86.7) in bad and (30, 57.1) in bad
    for pid, n in N_FITTING.items():
        for pct in TABLE[pid - 1]["experiment_pct"].values():
            assert any(round(100.0 * k / n, 1) == pct for k in range(n + 1))


def test_the_report_names_the_subjects_with_missing_ratings(tmp_path):
    """The validation study's page said "No subject was excluded: every subject rated every
    profile on every criterion" and "(n = 30)" in every caption, although V29 and V30 have
    no ratings of profiles 1-2 (n = 28 / 28 / 30; browser audit finding)."""
    from psychodrive.analysis import analyze_study
    from psychodrive.report import build_study_report, render_html

    study = load_study(STUDIES / "study1_validation")
    r = analyze_study(study)
    desc = r.descriptives
    # the independent count: subjects with a rating per profile
    rated = r.responses[r.responses["rating"].notna()]
    per_profile = rated.groupby("profile")["subject"].nunique().to_dict()
    assert sorted(desc[desc.criterion == "sportiness"].n) == sorted(per_profile.values())
    all_subjects = set(rated["subject"])
    lacking = {
        s
        for s in all_subjects
        if any(s not in set(rated[rated.profile == p].subject) for p in per_profile)
    }
    assert set(r.metadata["incomplete_subjects"]) == lacking == {"V29", "V30"}
    assert r.metadata["incomplete_subjects"]["V29"] == (
        "no rating of profile 1: all criteria; profile 2: all criteria"
    )
    html = render_html(build_study_report(r, study))
    assert "every subject rated every profile" not in html
    assert 'data-table="incomplete"' in html and "V30" in html
    assert "(n = 28–30 per profile)" in html and "(n = 30)" not in html
