"""benchmarks/run.py's report(): the text of RESULTS.md from the measured results, the same
however many times it is asked for (it is also how RESULTS.md is rebuilt from RESULTS.json)."""

from __future__ import annotations

import copy
import importlib.util
import json
import os
import sys

import pytest

from conftest import REPO

BENCHMARKS = REPO / "benchmarks"


@pytest.fixture(scope="module")
def run_module():
    """benchmarks/run.py as a module, leaving the environment and sys.path as they were (it
    sets the BLAS thread counts and puts benchmarks/ on the path when imported)."""
    environ, path = dict(os.environ), list(sys.path)
    try:
        spec = importlib.util.spec_from_file_location("benchmarks_run", BENCHMARKS / "run.py")
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
    finally:
        os.environ.clear()
        os.environ.update(environ)
        sys.path[:] = path
    return module


def test_report_is_the_same_when_called_again(run_module):
    results = json.loads((BENCHMARKS / "RESULTS.json").read_text())
    before = copy.deepcopy(results)
    first = run_module.report(results, quick=False)
    assert results == before  # the results are not changed by reporting them
    second = run_module.report(results, quick=False)
    assert second == first
    notes = first.split("\n## Notes\n\n", 1)[1].splitlines()
    assert notes and len(set(notes)) == len(notes), notes  # each note once
    assert sum(n.startswith("- graded binary: kernel") for n in notes) == 1


def test_the_benchmarks_name_the_commit_they_measured(tmp_path):
    # benchmarks/common.py: the checkout's short hash (and a note when the tracked files
    # differ from it), "unknown" outside a git checkout
    import subprocess

    spec = importlib.util.spec_from_file_location("benchmarks_common", BENCHMARKS / "common.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=REPO, capture_output=True,
                          text=True)
    if head.returncode != 0:
        pytest.skip("not a git checkout")
    assert module.git_commit(REPO).split(" ")[0] == head.stdout.strip()
    assert module.git_commit(tmp_path) == "unknown"
