import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import os

import pytest
from hypothesis import settings

# CI runs the property tests with a fixed example sequence, so that a green commit stays
# green; a plain `python -m pytest` explores new random examples each run (the edge cases
# it finds are pinned with @example once fixed).
settings.register_profile("ci", derandomize=True, print_blob=True)
if os.environ.get("HYPOTHESIS_PROFILE"):
    settings.load_profile(os.environ["HYPOTHESIS_PROFILE"])


@pytest.fixture
def figure_texts(monkeypatch):
    """The texts of every figure psychodrive renders while the test runs (one list per
    figure), e.g. to check a stamp."""
    from psychodrive import figures as pf

    seen: list[list[str]] = []
    real_render = pf.render

    def spy(fig, *args, **kwargs):
        seen.append([t.get_text() for t in fig.texts])
        return real_render(fig, *args, **kwargs)

    monkeypatch.setattr(pf, "render", spy)
    return seen
