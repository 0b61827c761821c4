"""Accuracy of ``plan --effects fitted`` against the generator it was fitted to (prints figures).

Usage: ``python bench/plan_fit_accuracy.py [N_FIT] [SIMS] [SEED] [--mid]``

Generates ``N_FIT`` (default 6000) synthetic subjects from study 1's bundled generator
spec (thresholds 1.3, 2.5, 3.5, 4.5; ``--mid`` puts them at the midpoints, the fitted
form's), fits the planner's generator to them (:func:`psychodrive.planner.fit_spec`) and
plans n = 20 with both specs (``SIMS`` simulated studies each, default 4000): the power
differences are the fitted form's bias plus the fit's sampling error.
"""

from __future__ import annotations

import dataclasses
import sys
import time
from pathlib import Path

from psychodrive.planner import fit_spec, plan_study
from psychodrive.study import load_study
from psychodrive.synth import generate, load_spec

STUDY = Path(__file__).resolve().parents[1] / "studies" / "study1_acc_jerk"


def main(argv: list[str]) -> None:
    mid = "--mid" in argv
    args = [a for a in argv if a != "--mid"]
    n_fit = int(args[0]) if len(args) > 0 else 6000
    sims = int(args[1]) if len(args) > 1 else 4000
    seed = int(args[2]) if len(args) > 2 else 11
    study = load_study(STUDY)
    true = load_spec(STUDY / "synth.toml")
    if mid:
        true = dataclasses.replace(
            true,
            criteria=tuple(
                dataclasses.replace(c, thresholds=(1.5, 2.5, 3.5, 4.5)) for c in true.criteria
            ),
        )
    big = dataclasses.replace(true, subjects=n_fit)
    df = generate(study, big, seed=seed).merge(study.profile_table(), on="profile")
    t0 = time.perf_counter()
    fitted = fit_spec(study, df)
    print(
        f"fit of {n_fit} subjects (data seed {seed}, thresholds "
        f"{'midpoints' if mid else 'as the spec'}): {time.perf_counter() - t0:.2f} s"
    )
    t0 = time.perf_counter()
    a = plan_study(study, true, [20], sims=sims, seed=5, reference_edt=None).power
    b = plan_study(study, fitted, [20], sims=sims, seed=6, reference_edt=None).power
    print(f"two plans of {sims} simulated studies at n = 20: {time.perf_counter() - t0:.1f} s")
    k = ["kind", "criterion", "factor", "level_a", "level_b"]
    m = a.merge(b, on=k, suffixes=("_spec", "_fitted"))
    m = m[m.kind.isin(["pairwise", "anova", "manova"])].copy()
    m["difference"] = m.power_fitted - m.power_spec
    print(m[[*k, "power_spec", "power_fitted", "difference"]].round(3).to_string(index=False))
    print(
        f"largest |difference| {m.difference.abs().max():.3f}, mean "
        f"{m.difference.abs().mean():.4f} (Monte-Carlo SE of one power <= "
        f"{(0.25 / sims) ** 0.5:.3f})"
    )


if __name__ == "__main__":
    main(sys.argv[1:])
