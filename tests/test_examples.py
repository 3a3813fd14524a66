"""The gallery in examples/: every script runs, prints what its docstring says, draws a picture."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from conftest import REPO, SHARED_DATA

EXAMPLES = sorted((REPO / "examples").glob("plot_*.py"))


def _run(script: Path, out: Path) -> str:
    env = {**os.environ, "MPLBACKEND": "Agg"}
    done = subprocess.run([sys.executable, str(script), str(out)], cwd=REPO, env=env,
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    image = np.asarray(Image.open(out).convert("L"))
    assert image.shape[0] > 200 and image.shape[1] > 200
    assert image.std() > 10  # not blank
    return done.stdout


def test_the_gallery_is_complete():
    assert {p.stem for p in EXAMPLES} >= {"plot_table1", "plot_recording", "plot_multiclass",
                                          "plot_thresholds"}


def test_table1(tmp_path):
    out = _run(REPO / "examples/plot_table1.py", tmp_path / "t.png")
    # Table I (Hadj Henni et al. 2019): case II (-0.798, -0.89875) dynamic; case I (-0.76, -0.4) not
    assert "case II        (-0.7980, -0.8987)  True" in out
    assert "case I         (-0.7600, -0.4000)  False" in out


def test_thresholds(tmp_path):
    out = _run(REPO / "examples/plot_thresholds.py", tmp_path / "t.png")
    assert "printed: epsilon (0.25, 0.25), eta (0.0, 0.25), delta (-0.375, -0.525)" in out


def test_multiclass(tmp_path):
    out = _run(REPO / "examples/plot_multiclass.py", tmp_path / "t.png")
    assert "recently human cells [[6, 12], [6, 13], [7, 12], [7, 13]]" in out


@pytest.mark.realdata
@pytest.mark.skipif(not SHARED_DATA.is_dir(), reason="../shared/data is absent")
def test_recording(tmp_path):
    out = _run(REPO / "examples/plot_recording.py", tmp_path / "t.png")
    import re

    steps, movers = (int(v) for v in re.search(r"(\d+) steps, (\d+) recently", out).groups())
    assert steps > 100 and movers > 0
