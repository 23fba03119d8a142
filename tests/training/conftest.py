"""The training tests share the predictor tests' tiny layouts and synthetic episodes."""

import sys
from pathlib import Path

# ``predict_synth`` lives beside the predictor tests (tests/predict); pytest puts only this
# folder on the path for the tests here.
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "predict"))
