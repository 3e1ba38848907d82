import os

import matplotlib
from hypothesis import settings

matplotlib.use("Agg")

# CI runs the property tests on a fixed sequence of examples (a red CI run then always means a code
# change); developers' runs keep drawing new examples and find new counterexamples.
settings.register_profile("ci", derandomize=True)
if os.environ.get("CI"):
    settings.load_profile("ci")
