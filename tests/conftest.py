import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import os

from hypothesis import settings

# CI runs the property tests with a fixed example sequence, so that a green commit stays
# green; a plain `python -m pytest` explores new random examples each run (the edge cases
# it finds are pinned with @example once fixed).
settings.register_profile("ci", derandomize=True, print_blob=True)
if os.environ.get("HYPOTHESIS_PROFILE"):
    settings.load_profile(os.environ["HYPOTHESIS_PROFILE"])
