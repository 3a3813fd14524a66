"""evgrid batch: a LocalCluster of 2 processes over the shared recordings plus a corrupt one."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

pytest.importorskip("distributed")
pa = pytest.importorskip("pyarrow")
import pyarrow.csv as pacsv  # noqa: E402
import pyarrow.parquet as pq  # noqa: E402

from conftest import SHARED_DATA  # noqa: E402
from evgrid.cli import main  # noqa: E402
from evgrid.cli.batch import recording_names  # noqa: E402

STATIONARY = SHARED_DATA / "leg_tracker/demo_stationary_simple_environment.bag"
MOVING = SHARED_DATA / "leg_tracker_benchmarks/general_tracking_moving_1_first36s.bag"
needs_data = pytest.mark.skipif(not STATIONARY.exists(), reason="../shared/data is absent")


def test_recording_names_are_unique_and_readable():
    assert recording_names(["a/x.bag", "b/x.bag", "c/intel.log.gz", "d/ros2folder/", "e/y.mcap"]) \
        == ["x", "x-2", "intel", "ros2folder", "y"]


@pytest.fixture(scope="module")
def batch_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("batch")
    corrupt = tmp / "corrupt.bag"
    corrupt.write_bytes(STATIONARY.read_bytes()[:200_000])  # truncated
    inputs = [str(STATIONARY), str(MOVING), str(corrupt)]
    out = tmp / "out"
    argv = ["batch", *inputs, "--sensor", "/scan", "--max-steps", "25", "--workers", "2",
            "--out", str(out)]
    code = main(argv)
    return code, out, argv


@needs_data
@pytest.mark.slow
def test_batch_records_failures_and_goes_on(batch_run):
    code, out, _ = batch_run
    summary = json.loads((out / "batch.json").read_text())
    status = {r["name"]: r["status"] for r in summary["recordings"]}
    assert status["demo_stationary_simple_environment"] == "done"
    assert status["corrupt"] == "failed"
    corrupt = next(r for r in summary["recordings"] if r["name"] == "corrupt")
    assert "corrupt.bag" in corrupt["error"] and "\n" not in corrupt["error"]
    assert code == 1  # some failed
    done = [r for r in summary["recordings"] if r["status"] == "done"]
    assert all(r["steps"] == 25 and r["seconds"] > 0 for r in done)
    assert summary["steps"] == sum(r["steps"] for r in done)


@needs_data
@pytest.mark.slow
def test_parquet_equals_the_concatenated_csv_files(batch_run):
    _, out, _ = batch_run
    summary = json.loads((out / "batch.json").read_text())
    table = pq.read_table(out / "objects.parquet")
    expected_rows = 0
    for r in summary["recordings"]:
        if r["status"] != "done":
            assert (table["recording"].to_pylist().count(r["name"])) == 0
            continue
        csv = pacsv.read_csv(out / r["name"] / "objects.csv")
        part = table.filter(pa.compute.equal(table["recording"], r["name"])).drop(["recording"])
        assert part.column_names == csv.column_names
        for name in csv.column_names:
            if csv[name].type == pa.string():
                assert part[name].to_pylist() == csv[name].to_pylist()
            else:
                assert part[name].to_pylist() == pytest.approx(csv[name].to_pylist())
        expected_rows += csv.num_rows
        assert r["objects"] == csv.num_rows
    assert table.num_rows == expected_rows == summary["objects"] > 0
    assert table.column_names[0] == "recording"


@needs_data
@pytest.mark.slow
def test_second_run_skips_what_is_done_unless_force(batch_run, capsys):
    _, out, argv = batch_run
    before = (out / "demo_stationary_simple_environment" / "run.json").stat().st_mtime_ns
    main(argv)
    summary = json.loads((out / "batch.json").read_text())
    skipped = {r["name"] for r in summary["recordings"] if r.get("skipped")}
    assert "demo_stationary_simple_environment" in skipped and "corrupt" not in skipped
    assert (out / "demo_stationary_simple_environment" / "run.json").stat().st_mtime_ns == before
    assert pq.read_table(out / "objects.parquet").num_rows == summary["objects"]
    main([*argv, "--force"])
    summary = json.loads((out / "batch.json").read_text())
    assert summary["skipped"] == 0


def _die_once(marker: str) -> int:
    """Kill the worker process the first time it runs (the marker file remembers)."""
    if not os.path.exists(marker):
        Path(marker).write_text("killed once")
        os._exit(1)
    return os.getpid()


@pytest.mark.slow
def test_a_killed_workers_task_is_retried(tmp_path):
    import argparse

    import cloudpickle
    import test_batch as this
    from distributed import wait

    from evgrid.cli.batch import _client

    cloudpickle.register_pickle_by_value(this)  # the workers cannot import the test module
    args = argparse.Namespace(scheduler=None, workers=2, worker_memory="auto")
    client, cluster = _client(args)
    try:
        future = client.submit(_die_once, str(tmp_path / "marker"), pure=False)
        wait(future, timeout=120)
        assert future.status == "finished"
        assert (tmp_path / "marker").exists()
        assert future.result() != os.getpid()
    finally:
        client.close()
        cluster.close()
        cloudpickle.unregister_pickle_by_value(this)


def test_bad_options_are_one_line_errors(tmp_path, capsys):
    assert main(["batch", str(tmp_path / "none.bag"), "--out", str(tmp_path / "o")]) == 2
    assert "does not exist" in capsys.readouterr().err
    (tmp_path / "file").write_text("x")
    assert main(["batch", str(tmp_path / "file"), "--out", str(tmp_path / "file")]) == 2
    assert "not a folder" in capsys.readouterr().err
