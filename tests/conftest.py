"""Test-suite configuration: reproducible property tests under CI."""

import os

from hypothesis import settings

# CI runs every property test on the same examples (derandomized), so a red run can be
# reproduced and a green one means the same thing each time; locally examples stay random.
settings.register_profile("ci", derandomize=True, print_blob=True)
if os.environ.get("CI"):
    settings.load_profile("ci")
