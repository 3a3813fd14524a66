"""Issue 10: evgrid never touches what it did not write, survives every stop and every bad input.

Each defect of the issue has a test here that failed on main before the fix; the bad inputs that
already passed have one too, so that they stay passing.
"""

from __future__ import annotations

import errno
import json
import os
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from rosbag_factory import moving_robot_messages, write_recording

from evgrid.cli import describe_error, main
from evgrid.errors import OutputError
from evgrid.io import outputs
from evgrid.io.outputs import MANIFEST, STAGING_PREFIX, OutputFolder, inspect_folder

RUN_OUTPUTS = [MANIFEST, "evgrid.bag", "map.pgm", "map.yaml", "objects.csv", "run.gif",
               "run.json", "summary.png", "tracks.csv"]


@pytest.fixture(scope="module")
def small_bag(tmp_path_factory):
    """A robot driving down a corridor past a person: 8 scans with odometry."""
    path = tmp_path_factory.mktemp("bags") / "small.bag"
    messages, _ = moving_robot_messages(path, steps=8)
    return write_recording(path, messages)


def _run(bag, out, *extra):
    return main(["run", str(bag), "--sensor", "/scan", "--odom", "/odom", "--resolution", "0.1",
                 "--size", "6", "--gif-frames", "2", "--out", str(out), *extra])


def _names(folder):
    return sorted(p.name for p in Path(folder).iterdir())


def _staging(folder):
    return [p.name for p in Path(folder).iterdir() if p.name.startswith(STAGING_PREFIX)]


def _error_line(capsys):
    err = capsys.readouterr().err.strip().splitlines()
    lines = [line for line in err if line.startswith("error:")]
    assert len(lines) == 1 and "Traceback" not in "\n".join(err), err
    return lines[0]


# ---- defect 1: demo --out replaced the whole folder ---------------------------------------------


def test_demo_refuses_a_folder_with_user_files_and_keeps_them(tmp_path, capsys):
    user = tmp_path / "u"
    (user / "sub").mkdir(parents=True)
    (user / "thesis.tex").write_text("draft")
    (user / "sub" / "data.csv").write_text("s")
    assert main(["demo", "--out", str(user), "--steps", "1"]) == 2
    line = _error_line(capsys)
    assert "did not write (sub, thesis.tex)" in line and "--force" in line
    assert _names(user) == ["sub", "thesis.tex"] and _names(tmp_path) == ["u"]
    # --force writes beside them and leaves them alone
    assert main(["demo", "--out", str(user), "--steps", "1", "--force"]) == 0
    assert (user / "thesis.tex").read_text() == "draft"
    assert (user / "sub" / "data.csv").read_text() == "s"
    assert _names(user) == [MANIFEST, "conflict_pairs.png", "frames", "metrics.json", "run.gif",
                            "sub", "thesis.tex"]


def test_demo_into_the_current_folder_and_into_itself_from_inside(tmp_path, monkeypatch, capsys):
    here = tmp_path / "x"
    here.mkdir()
    monkeypatch.chdir(here)
    assert main(["demo", "--out", ".", "--steps", "1"]) == 0  # main: EBUSY traceback
    first = json.loads((here / MANIFEST).read_text())
    (here / "mine.txt").write_text("mine")
    assert main(["demo", "--out", "../x", "--steps", "1"]) == 2  # main: files stranded, exit 2
    assert "mine.txt" in _error_line(capsys)
    assert main(["demo", "--out", "../x", "--steps", "1", "--seed", "1", "--force"]) == 0
    assert (here / "mine.txt").read_text() == "mine"
    assert json.loads((here / MANIFEST).read_text())["outputs"] == first["outputs"]
    assert json.loads((here / "metrics.json").read_text())["seed"] == 1
    assert _names(tmp_path) == ["x"] and _staging(here) == []


def test_demo_out_naming_a_file_is_one_line(tmp_path, capsys):
    target = tmp_path / "afile"
    target.write_text("f")
    assert main(["demo", "--out", str(target), "--steps", "1"]) == 2  # main: FileExistsError
    assert "is a file, not a folder" in _error_line(capsys)
    assert target.read_text() == "f"


# ---- defect 2: run --out overwrote or deleted files it did not write -----------------------------


def test_run_never_overwrites_user_files(tmp_path, small_bag, capsys):
    out = tmp_path / "r"
    out.mkdir()
    (out / "objects.csv").write_text("mine")
    (out / "run.json").write_text("mine")
    for extra in ([], ["--force"]):  # a name clash is refused even with --force
        assert _run(small_bag, out, *extra) == 2
        assert "objects.csv, run.json, not written by evgrid" in _error_line(capsys)
        assert (out / "objects.csv").read_text() == "mine" == (out / "run.json").read_text()
        assert _names(out) == ["objects.csv", "run.json"]


def test_run_never_removes_a_user_folder_named_like_an_output(tmp_path, small_bag, capsys):
    out = tmp_path / "r2"
    (out / "evgrid").mkdir(parents=True)
    (out / "evgrid" / "important.db").write_text("keep")
    assert _run(small_bag, out, "--format", "rosbag2", "--force") == 2  # main: rmtree'd it
    assert "evgrid, not written by evgrid" in _error_line(capsys)
    assert (out / "evgrid" / "important.db").read_text() == "keep"


def test_a_rerun_replaces_only_evgrids_own_outputs(tmp_path, small_bag, capsys):
    out = tmp_path / "r3"
    assert _run(small_bag, out) == 0
    assert _names(out) == RUN_OUTPUTS
    (out / "notes.txt").write_text("mine")
    assert _run(small_bag, out, "--format", "mcap") == 2  # a foreign file: refused
    assert "notes.txt" in _error_line(capsys)
    assert _run(small_bag, out, "--format", "mcap", "--force") == 0
    # main kept evgrid.bag beside evgrid.mcap while run.json listed only the new outputs
    assert _names(out) == sorted([n for n in RUN_OUTPUTS if n != "evgrid.bag"]
                                 + ["evgrid.mcap", "notes.txt"])
    summary = json.loads((out / "run.json").read_text())
    manifest = json.loads((out / MANIFEST).read_text())
    assert sorted(summary["outputs"]) == sorted(manifest["outputs"])
    assert (out / "notes.txt").read_text() == "mine"


def test_an_output_the_user_changed_is_no_longer_evgrids(tmp_path, small_bag, capsys):
    out = tmp_path / "r4"
    assert _run(small_bag, out) == 0
    (out / "objects.csv").write_text("edited by hand\n")
    assert _run(small_bag, out, "--force") == 2
    assert "objects.csv, changed since evgrid wrote it" in _error_line(capsys)
    assert (out / "objects.csv").read_text() == "edited by hand\n"
    (out / "frames").mkdir()  # and a file dropped into an output folder makes it foreign
    assert inspect_folder(out).foreign == ("frames", "objects.csv")


def test_rosbag2_output_data_file_has_its_final_name(tmp_path, small_bag):
    out = tmp_path / "r5"
    assert _run(small_bag, out, "--format", "rosbag2") == 0
    assert _names(out / "evgrid") == ["evgrid.db3", "metadata.yaml"]  # main: .evgrid.tmp-XXXX.db3
    from evgrid.io import Recording

    with Recording(out / "evgrid") as rec:
        assert {i.count for i in rec.topics.values()} == {8}


# ---- defect 5: outputs appear all at once or not at all ----------------------------------------


def test_a_failure_during_the_final_move_keeps_the_previous_run(tmp_path, small_bag, monkeypatch,
                                                               capsys):
    out = tmp_path / "r6"
    assert _run(small_bag, out) == 0
    before = {name: (out / name).read_bytes() for name in RUN_OUTPUTS}
    real = os.replace

    def failing(src, dst, *args, **kwargs):
        if Path(src).name == "summary.png" and Path(src).parent.name.startswith(STAGING_PREFIX):
            raise OSError(errno.ENOSPC, "No space left on device")
        return real(src, dst, *args, **kwargs)

    monkeypatch.setattr(outputs.os, "replace", failing)
    assert _run(small_bag, out, "--max-steps", "3") == 2
    assert "no space left on the device" in _error_line(capsys)
    # main: the new run.json and objects.csv beside the old summary.png
    assert {name: (out / name).read_bytes() for name in RUN_OUTPUTS} == before
    assert _names(out) == RUN_OUTPUTS


def _write_run(folder, text, names=("a.txt", "b.txt", "c")):
    with OutputFolder(folder, names) as staged:
        for name in names[:-1]:
            staged.path(name).write_text(f"{text} {name}")
        staged.path(names[-1]).mkdir()
        (staged.path(names[-1]) / "inner.txt").write_text(f"{text} inner")


def _contents(folder):
    return {p.relative_to(folder).as_posix(): p.read_text() for p in sorted(folder.rglob("*"))
            if p.is_file() and p.name != MANIFEST}


@pytest.mark.parametrize("moves", range(8))
def test_a_run_killed_during_the_swap_is_rolled_back_by_the_next(tmp_path, monkeypatch, moves):
    """Kill the swap after each possible number of renames: the next run restores the old
    outputs exactly (or, once the manifest moved, keeps the new ones), never a mix."""
    folder = tmp_path / "out"
    _write_run(folder, "old")
    old = _contents(folder)
    real = os.replace
    done = []

    class Killed(BaseException):
        pass

    def dying(src, dst, *args, **kwargs):
        if len(done) == moves:
            raise Killed
        done.append(src)
        return real(src, dst, *args, **kwargs)

    run = OutputFolder(folder, ("a.txt", "b.txt", "c"))
    run.open()
    for name in ("a.txt", "b.txt"):
        run.path(name).write_text(f"new {name}")
    run.path("c").mkdir()
    (run.path("c") / "inner.txt").write_text("new inner")
    # a kill runs no clean-up: no undo, no abort
    monkeypatch.setattr(outputs, "_undo", lambda *a: (_ for _ in ()).throw(Killed()))
    monkeypatch.setattr(run, "abort", lambda: None)
    monkeypatch.setattr(outputs.os, "replace", dying)
    with pytest.raises(Killed):
        run.commit()
    monkeypatch.undo()
    os.close(run._staging_fd)  # the process is gone: its lock with it
    run._staging_fd = None
    seen = inspect_folder(folder)
    assert seen.staging  # the killed run's staging folder is still there, recognisable
    _write_run(folder, "next")  # the next run clears it first
    assert _contents(folder) == {k: v.replace("old", "next") for k, v in old.items()}
    assert _staging(folder) == []


def _outputs_of(folder):
    """The outputs of _write_run as the folder holds them (not its staging folder's)."""
    return {name: (folder / name).read_text() for name in ("a.txt", "b.txt", "c/inner.txt")}


def _written(text):
    """What _write_run(folder, text) puts in the folder, as _outputs_of reads it."""
    return {"a.txt": f"{text} a.txt", "b.txt": f"{text} b.txt", "c/inner.txt": f"{text} inner"}


def _signal_in_the_swap(monkeypatch, signum, *, then=lambda: None):
    """Send ``signum`` to the process at the start of each swap, let its handler have 0.1 s to
    run (it would, in the main thread, between two bytecodes), call ``then``, and swap."""
    real = outputs._swap

    def swap(*args):
        os.kill(os.getpid(), signum)
        for _ in range(20):
            time.sleep(0.005)
        then()
        real(*args)

    monkeypatch.setattr(outputs, "_swap", swap)


@pytest.mark.skipif(not hasattr(signal, "SIGHUP"), reason="POSIX signals")
def test_a_signal_in_the_swap_waits_for_its_end_whichever_thread_takes_it(tmp_path,
                                                                          monkeypatch):
    """The main thread commits while another thread, which blocks no signal, is alive (as the
    kernels' pool is in evgrid run): the kernel hands that thread the signal, and its handler
    runs once the swap is over, on the new outputs. main blocked the signal in the committing
    thread only, and the handler ran in the middle of the swap, on the old outputs."""
    folder = tmp_path / "out"
    _write_run(folder, "old")
    seen = []
    previous = signal.signal(signal.SIGHUP, lambda number, frame: seen.append(
        (number, _outputs_of(folder))))
    idle = threading.Event()
    other = threading.Thread(target=idle.wait)
    other.start()
    try:
        _signal_in_the_swap(monkeypatch, signal.SIGHUP)
        _write_run(folder, "new")
    finally:
        idle.set()
        other.join()
        signal.signal(signal.SIGHUP, previous)
    assert seen == [(signal.SIGHUP, _written("new"))]
    assert _outputs_of(folder) == _written("new") and _staging(folder) == []


@pytest.mark.skipif(not hasattr(signal, "SIGHUP"), reason="POSIX signals")
def test_a_signal_with_its_default_action_ends_the_process_after_the_swap(tmp_path):
    """SIGTERM at its default (the process ends) in the swap of a process with a second
    thread: the process ends by it, with the new outputs committed whole; only its staging
    folder (the replaced outputs) is left, which the next run clears. main ended mid-swap."""
    folder = tmp_path / "out"
    _write_run(folder, "old")
    child = textwrap.dedent(f"""
        import os, signal, threading, time
        from evgrid.io import outputs
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        threading.Thread(target=threading.Event().wait, daemon=True).start()
        real = outputs._swap
        def swap(*args):
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(0.1)
            real(*args)
        outputs._swap = swap
        with outputs.OutputFolder({str(folder)!r}, ["a.txt", "b.txt", "c"]) as staged:
            for name in ("a.txt", "b.txt"):
                staged.path(name).write_text("new " + name)
            staged.path("c").mkdir()
            (staged.path("c") / "inner.txt").write_text("new inner")
        print("not reached")
    """)
    done = subprocess.run([sys.executable, "-c", child], capture_output=True, text=True,
                          timeout=60)
    assert done.returncode == -signal.SIGTERM and "not reached" not in done.stdout, done
    assert _outputs_of(folder) == _written("new")
    (left,) = _staging(folder)
    assert left.startswith(STAGING_PREFIX)
    _write_run(folder, "next")
    assert _outputs_of(folder) == _written("next") and _staging(folder) == []


@pytest.mark.skipif(not hasattr(signal, "SIGHUP"), reason="POSIX signals")
def test_a_worker_thread_commits_whole_and_the_main_thread_takes_the_signal(tmp_path,
                                                                            monkeypatch):
    """evgrid batch commits each recording on a dask worker's thread, where no handler can be
    set (signal.signal raises ValueError there): the commit installs none, blocks the signals
    in its own thread, and completes; a signal sent during the swap runs its handler in the
    main thread (the swap waits for it to have run), and the folder holds the new outputs
    whole. A commit that set handlers in any thread failed here with that ValueError."""
    folder = tmp_path / "out"
    _write_run(folder, "old")
    handled, ran = [], threading.Event()

    def handler(number, frame):
        handled.append(threading.current_thread() is threading.main_thread())
        ran.set()

    previous = signal.signal(signal.SIGHUP, handler)
    failures = []

    def commit():
        try:
            _write_run(folder, "new")
        except BaseException as err:  # the test reads it in the main thread
            failures.append(err)

    _signal_in_the_swap(monkeypatch, signal.SIGHUP, then=lambda: ran.wait(10))
    worker = threading.Thread(target=commit)
    deadline = time.monotonic() + 30
    try:
        worker.start()
        while worker.is_alive() and time.monotonic() < deadline:
            worker.join(0.05)  # the main thread runs the handler, whichever thread took it
    finally:
        signal.signal(signal.SIGHUP, previous)
    assert not worker.is_alive() and failures == []
    assert handled == [True]
    assert _outputs_of(folder) == _written("new")
    assert _staging(folder) == []


# ---- defect 7: OS errors reach the user as tracebacks --------------------------------------------


def test_read_only_out_is_one_line(tmp_path, small_bag, monkeypatch, capsys):
    real = os.mkdir

    def denied(path, *args, **kwargs):
        if "ro" in Path(path).parts:
            raise PermissionError(errno.EACCES, "Permission denied", str(path))
        return real(path, *args, **kwargs)

    monkeypatch.setattr(os, "mkdir", denied)
    assert _run(small_bag, tmp_path / "ro" / "sub") == 2
    assert "permission denied" in _error_line(capsys)
    assert _names(tmp_path) == []


@pytest.mark.skipif(os.name != "posix" or os.geteuid() == 0,
                    reason="root writes into read-only folders")
def test_read_only_out_for_real(tmp_path, small_bag, capsys):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        assert _run(small_bag, ro) == 2
        assert "permission denied" in _error_line(capsys)
    finally:
        ro.chmod(0o755)


def test_out_under_a_file_is_one_line(tmp_path, small_bag, capsys):
    (tmp_path / "afile").write_text("f")
    assert _run(small_bag, tmp_path / "afile" / "sub") == 2  # main: FileExistsError traceback
    assert "afile is a file, not a folder" in _error_line(capsys)


def test_the_error_handler_decides_in_one_place(tmp_path):
    from PIL import Image

    assert describe_error(PermissionError(errno.EACCES, "Permission denied", "/x")) == (
        "Permission denied: '/x'")
    assert describe_error(FileExistsError(errno.EEXIST, "File exists", "/x")) == (
        "File exists: '/x'")
    assert describe_error(OSError(errno.ENOSPC, "No space left on device")) == (
        "No space left on device")
    assert "not enough memory" in describe_error(MemoryError("Unable to allocate 135. TiB"))
    assert "too large" in describe_error(Image.DecompressionBombError("Image size exceeds"))
    assert describe_error(OutputError("x")) == "x"
    for bug in (ZeroDivisionError(), ValueError("operands could not be broadcast"),
                OSError("no errno"), KeyError("k")):
        assert describe_error(bug) is None  # a bug keeps its traceback


def test_memory_error_and_bugs_through_main(monkeypatch, capsys):
    from evgrid.cli import thresholds

    def out_of_memory(args):
        raise MemoryError("Unable to allocate 23.8 GiB")

    monkeypatch.setattr(thresholds, "run", out_of_memory)
    assert main(["thresholds"]) == 2
    assert "not enough memory (Unable to allocate 23.8 GiB)" in _error_line(capsys)

    def bug(args):
        raise ZeroDivisionError("a bug")

    monkeypatch.setattr(thresholds, "run", bug)
    with pytest.raises(ZeroDivisionError):
        main(["thresholds"])


def test_decompression_bomb_map_is_an_input_error(tmp_path):
    from evgrid.errors import InputFormatError
    from evgrid.io import read_map

    (tmp_path / "bomb.pgm").write_bytes(b"P5\n30000 30000\n255\n" + bytes(100))
    (tmp_path / "bomb.yaml").write_text(
        "image: bomb.pgm\nresolution: 0.05\norigin: [0, 0, 0]\nnegate: 0\n"
        "occupied_thresh: 0.65\nfree_thresh: 0.196\n")
    with pytest.raises(InputFormatError, match="too large"):
        read_map(tmp_path / "bomb.yaml")


# ---- defect 3: memory is estimated before anything is allocated --------------------------------


@pytest.mark.parametrize("extra, part", [
    (["--size", "2000"], "the world canvas"),         # main: 23.8 GB, then the OOM killer
    (["--resolution", "1e-6"], "the world canvas"),   # main: "Unable to allocate 135. TiB"
    (["--size", "1e9"], "the world canvas"),          # main: NumPy's "array is too big"
])
def test_absurd_sizes_are_refused_before_allocating(tmp_path, small_bag, capsys, extra, part):
    import resource

    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    assert _run(small_bag, tmp_path / "big", *extra) == 2
    line = _error_line(capsys)
    assert "would need about" in line and "available" in line and part in line
    assert "--resolution" in line and "--size" in line
    assert resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before < 200_000  # kB
    assert _names(tmp_path) == []


def test_memory_limit_names_the_option_of_the_largest_part(tmp_path, small_bag, monkeypatch,
                                                           capsys):
    from evgrid.io import system

    monkeypatch.setattr(system, "available_memory", lambda: 1000)
    assert _run(small_bag, tmp_path / "tight") == 2
    line = _error_line(capsys)
    assert "more than the 1 kB available" in line


def test_memory_estimate_is_pure_and_grows_with_each_part():
    from evgrid.memory import estimate_run_memory

    small = estimate_run_memory((100, 100), n_sensors=1, canvas_shape=(100, 100))
    assert estimate_run_memory((200, 200), n_sensors=1, canvas_shape=(100, 100)).window == (
        4 * small.window)
    assert estimate_run_memory((100, 100), n_sensors=2, canvas_shape=(100, 100)).window > (
        small.window)
    assert estimate_run_memory((100, 100), n_sensors=1, canvas_shape=(1000, 100)).canvas == (
        10 * small.canvas)
    assert estimate_run_memory((100, 100), n_sensors=1, decision="graded").window > small.window
    huge = estimate_run_memory((2 * 10**10,) * 2, n_sensors=1, canvas_shape=(2 * 10**10,) * 2)
    assert huge.total > 10**20  # Python integers: no overflow


def test_a_ros1_bag_costs_its_index_of_every_message():
    # rosbags' ROS1 reader holds an index entry per message while the bag is open
    from evgrid.errors import ParameterError
    from evgrid.memory import INDEX_BYTES_PER_MESSAGE, check_memory, estimate_run_memory

    plain = estimate_run_memory((100, 100), n_sensors=1, steps=1000)
    ros1 = estimate_run_memory((100, 100), n_sensors=1, steps=1000, indexed_messages=10**7)
    assert ros1.total - plain.total == ros1.index == 10**7 * INDEX_BYTES_PER_MESSAGE
    assert plain.index == 0 and ros1.largest() == "index"
    with pytest.raises(ParameterError, match="rosbags' index of every message.*MCAP"):
        check_memory(ros1, 10**9, lowered_by={"index": "convert it to MCAP"})


def test_a_run_counts_the_ros1_index_and_names_the_conversion(tmp_path, small_bag, monkeypatch,
                                                              capsys):
    # evgrid run passes the bag's messages to the estimate: with an index entry made very
    # large, the index is the largest part and the refusal says how to do without it
    from evgrid import memory
    from evgrid.io import system

    monkeypatch.setattr(memory, "INDEX_BYTES_PER_MESSAGE", 10**12)
    monkeypatch.setattr(system, "available_memory", lambda: 10**12)
    assert _run(small_bag, tmp_path / "indexed") == 2
    line = _error_line(capsys)
    assert "rosbags' index of every message of the ROS1 bag" in line
    assert f"convert {small_bag.name} to MCAP" in line and "rosbags-convert" in line
    assert _names(tmp_path) == []


def test_a_long_recording_costs_its_steps_not_its_messages():
    # issue 12: the messages are read lazily; a few numbers per step remain (STEP_BYTES)
    from evgrid.errors import ParameterError
    from evgrid.memory import STEP_BYTES, check_memory, estimate_run_memory

    short = estimate_run_memory((100, 100), n_sensors=1, steps=10)
    long = estimate_run_memory((100, 100), n_sensors=1, steps=10**7)
    assert long.total - short.total == (10**7 - 10) * STEP_BYTES
    assert long.largest() == "steps" and short.largest() == "window"
    with pytest.raises(ParameterError, match="per-step records of a long recording.*--max-steps"):
        check_memory(long, 10**9, lowered_by={"steps": "use --max-steps"})


# ---- defect 8: messages ------------------------------------------------------------------------


@pytest.mark.parametrize("argv, expected", [
    (["demo", "--seed", "-1", "--steps", "1"], "--seed must be a non-negative integer, got -1"),
    (["thresholds", "--prediction", "range"], "--prediction range applies to the derived"),
])
def test_messages_name_the_option(tmp_path, capsys, argv, expected):
    assert main([*argv, *(["--out", str(tmp_path / "o")] if argv[0] == "demo" else [])]) == 2
    assert expected in _error_line(capsys)


def test_max_range_message_names_max_range(tmp_path, small_bag, capsys):
    assert _run(small_bag, tmp_path / "m", "--max-range", "-1") == 2
    line = _error_line(capsys)
    assert "max_range must be > 0 metres" in line and "-1.0" in line and "size" not in line


def test_a_misspelt_option_gets_the_subcommands_usage_and_a_suggestion(small_bag, capsys):
    with pytest.raises(SystemExit) as stop:
        main(["run", str(small_bag), "--sensr", "/scan"])
    assert stop.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith("usage: evgrid run ")
    assert "unrecognized arguments: --sensr /scan (did you mean --sensor?)" in err


# ---- defect 4: SIGINT, SIGTERM, SIGHUP and SIGKILL, each followed by a rerun --------------------


@pytest.fixture(scope="module")
def long_bag(tmp_path_factory):
    path = tmp_path_factory.mktemp("bags") / "long.bag"
    messages, _ = moving_robot_messages(path, steps=400, speed=0.05)
    return write_recording(path, messages)


def _start_run(bag, out):
    command = [sys.executable, "-m", "evgrid", "run", str(bag), "--sensor", "/scan", "--odom",
               "/odom", "--resolution", "0.02", "--size", "16", "--gif-frames", "2", "--out",
               str(out), "--force"]
    return subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=_default_stop_signals)


def _default_stop_signals() -> None:
    """The child's SIGINT and SIGHUP as a terminal gives them: a test run started in the
    background of a non-interactive shell (``pytest ... &``) ignores SIGINT, ``nohup`` SIGHUP,
    and the ignored disposition passes to the child, which then rightly keeps it ignored
    (Python installs its KeyboardInterrupt handler only over the default; evgrid leaves an
    ignored SIGHUP ignored) and runs to its end."""
    for signum in (signal.SIGINT, signal.SIGHUP, signal.SIGTERM):
        signal.signal(signum, signal.SIG_DFL)


@pytest.mark.slow
@pytest.mark.parametrize("signame, code", [("SIGINT", 130), ("SIGTERM", 143), ("SIGHUP", 129),
                                           ("SIGKILL", -9)])
def test_a_stopped_run_leaves_the_previous_output_and_the_rerun_cleans_up(
        tmp_path, small_bag, long_bag, signame, code):
    out = tmp_path / "out"
    assert _run(small_bag, out) == 0
    before = {name: (out / name).read_bytes() for name in RUN_OUTPUTS}
    proc = _start_run(long_bag, out)
    deadline = time.monotonic() + 120
    while not _staging(out) and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    assert proc.poll() is None, proc.communicate()
    time.sleep(0.3)  # well inside the steps
    proc.send_signal(getattr(signal, signame))
    _, err = proc.communicate(timeout=120)
    # The shell sees 128 + the signal either way; CPython may end itself by the signal after a
    # KeyboardInterrupt that arrived inside an import (its _Py_UnhandledKeyboardInterrupt).
    assert proc.returncode in ({code, 128 - code} if code > 0 else {code}), err
    assert {name: (out / name).read_bytes() for name in RUN_OUTPUTS} == before
    if signame == "SIGKILL":
        (left,) = _staging(out)  # recognisable: the killed run's pid is in its name
        assert left.startswith(f"{STAGING_PREFIX}{proc.pid}-")
    else:
        lines = err.strip().splitlines()
        assert "Traceback" not in err and lines[-1].startswith("error: "), err
        assert _staging(out) == []
    assert _run(small_bag, out, "--max-steps", "4") == 0
    assert _staging(out) == [] and _names(out) == RUN_OUTPUTS
    assert json.loads((out / "run.json").read_text())["steps"] == 4


def _png() -> bytes:
    import io

    from PIL import Image

    buffer = io.BytesIO()
    Image.new("RGB", (2, 2)).save(buffer, format="PNG")
    return buffer.getvalue()


def _old_run_leftover(folder: Path) -> None:
    """What evgrid run (before the manifest) left in ``.OUT.tmp-<hex8>`` when killed: outputs and
    its writers' temporaries (a rosbag2 folder, atomic_write's and the map writer's)."""
    folder.mkdir()
    (folder / "evgrid.bag").write_bytes(b"#ROSBAG V2.0\n" + bytes(64))
    (folder / "objects.csv").write_text("stamp,step,kind,x,y,sensor_x,sensor_y,cells\n1.0,0,"
                                        "recently_occupied,0.1,0.2,0.3,0.4,3\n")
    (folder / "summary.png").write_bytes(_png())
    (folder / "run.gif").write_bytes(b"GIF89a" + bytes(32))
    (folder / "map.pgm").write_bytes(b"P5\n2 2\n255\n" + bytes(4))
    (folder / "map.yaml").write_text("image: map.pgm\n")
    (folder / "run.json").write_text('{"steps": 3')  # cut short
    (folder / ".run.gif.k2_x9q0a.tmp").write_bytes(b"GIF")
    (folder / ".map.yaml.tmp-0f1e2d3c").write_text("ima")
    (folder / ".evgrid.bag.tmp-89abcdef.bag").write_bytes(b"#ROS")
    bag = folder / ".evgrid.tmp-0123abcd"
    bag.mkdir()
    (bag / "metadata.yaml").write_text("rosbag2_bagfile_information:\n")
    (bag / ".evgrid.tmp-0123abcd.db3").write_bytes(b"SQLite format 3\x00")
    committed = folder / "evgrid"
    committed.mkdir()
    (committed / "metadata.yaml").write_text("rosbag2_bagfile_information:\n")
    (committed / ".evgrid.tmp-4567cdef.db3").write_bytes(b"SQLite format 3\x00")


def _old_demo_leftover(folder: Path) -> None:
    """What evgrid demo (before the manifest) left in ``.OUT.tmp-<mkdtemp name>``."""
    folder.mkdir()
    (folder / "frames").mkdir()
    for k in range(3):
        (folder / "frames" / f"frame_{k:03d}.png").write_bytes(_png())
    (folder / "frames" / ".frame_003.png.a1b2c3d4.tmp").write_bytes(b"\x89PN")
    (folder / "conflict_pairs.png").write_bytes(_png())
    (folder / "metrics.json").write_text("{}")


def test_old_style_staging_folders_beside_out_are_removed_by_the_next_run(tmp_path, small_bag):
    # evgrid before the manifest staged beside --out in .OUT.tmp-*; a killed run left it there
    out = tmp_path / "out"
    _old_run_leftover(tmp_path / ".out.tmp-1a2b3c4d")
    _old_demo_leftover(tmp_path / ".out.tmp-k3j_x9q2")
    (tmp_path / ".out.tmp-zz0_9aaa").mkdir()  # killed right after mkdtemp
    assert [p.name for p in outputs.old_staging_leftovers(out)] == [
        ".out.tmp-1a2b3c4d", ".out.tmp-k3j_x9q2", ".out.tmp-zz0_9aaa"]
    assert _run(small_bag, out) == 0
    assert _names(tmp_path) == ["out"]
    # also when --out exists, from inside it ("--out ."), and given through a relative path
    _old_demo_leftover(tmp_path / ".out.tmp-abcdefgh")
    cwd = os.getcwd()
    try:
        os.chdir(out)
        assert _run(small_bag, Path("."), "--max-steps", "4") == 0
    finally:
        os.chdir(cwd)
    assert _names(tmp_path) == ["out"] and _names(out) == RUN_OUTPUTS


def _tree(folder: Path) -> dict:
    return {str(p.relative_to(folder)): (p.read_bytes() if p.is_file() and not p.is_symlink()
                                         else os.readlink(p) if p.is_symlink() else None)
            for p in sorted(folder.rglob("*"))}


@pytest.mark.parametrize("spoil", [
    "a user's file", "a picture that is not one", "a CSV of someone else", "a link",
    "a folder evgrid never made", "a file inside frames evgrid never made",
    "a file inside the bag folder evgrid never made"])
def test_old_style_folders_not_provably_evgrids_are_left_alone(tmp_path, spoil):
    out = tmp_path / "out"
    leftover = tmp_path / ".out.tmp-1a2b3c4d"
    _old_run_leftover(leftover)
    demo = tmp_path / ".out.tmp-k3j_x9q2"
    _old_demo_leftover(demo)
    if spoil == "a user's file":
        (leftover / "thesis.tex").write_text("draft")
    elif spoil == "a picture that is not one":
        (leftover / "summary.png").write_text("my notes, named like a picture")
    elif spoil == "a CSV of someone else":
        (leftover / "objects.csv").write_text("name,price\napple,3\n")
    elif spoil == "a link":
        (leftover / "run.json").unlink()
        os.symlink(tmp_path / "elsewhere", leftover / "run.json")
    elif spoil == "a folder evgrid never made":
        (leftover / "data").mkdir()
    elif spoil == "a file inside frames evgrid never made":
        (demo / "frames" / "holiday.png").write_bytes(_png())
    else:
        (leftover / "evgrid" / "notes.txt").write_text("mine")
    spoiled = leftover if "frames" not in spoil else demo
    other = demo if spoiled is leftover else leftover
    # neighbours that are not old staging folders of this --out at all
    foreign = {tmp_path / ".out.tmp-short": "a name too short",
               tmp_path / ".other.tmp-1a2b3c4d": "another output's",
               tmp_path / ".out.old-1a2b3c4d": "a user's folder set aside by an old demo"}
    for path, text in foreign.items():
        path.mkdir()
        (path / "run.json").write_text(text)
    before = {p: _tree(p) for p in (spoiled, *foreign)}
    assert outputs.old_staging_leftovers(out) == [other]
    with OutputFolder(out, ["numbers.txt"]) as staged:
        staged.path("numbers.txt").write_text("1 2 3")
    assert staged.removed_old_leftovers == (other,)
    assert not other.exists()
    assert {p: _tree(p) for p in (spoiled, *foreign)} == before


def test_a_file_appearing_in_an_old_leftover_during_its_removal_stays(tmp_path, monkeypatch):
    leftover = tmp_path / ".out.tmp-1a2b3c4d"
    _old_demo_leftover(leftover)
    real = outputs._old_entries

    def then_the_user_writes(path):
        entries = real(path)
        (path / "frames" / "mine.txt").write_text("written meanwhile")
        return entries

    monkeypatch.setattr(outputs, "_old_entries", then_the_user_writes)
    assert outputs._remove_old_leftover(leftover) is False
    assert _names(leftover) == ["frames"] and _names(leftover / "frames") == ["mine.txt"]


# ---- defect 6: the public algebra checks its input ---------------------------------------------

import evgrid  # noqa: E402
from evgrid.errors import EvgridError, GeometryError, InputFormatError, MassError  # noqa: E402

_PAIRWISE = ("combine_conjunctive", "combine_dempster", "difbetp", "conflict_pair")
_GOOD = [0.0, 0.95, 0.0, 0.05]


@pytest.mark.parametrize("name", _PAIRWISE)
@pytest.mark.parametrize("bad, error, words", [
    ([0, 0.5, 0.51, 0], MassError, "sum to 1"),      # main: Dempster's masses summed to 1.02
    ([np.nan, 0.5, 0.5, 0], MassError, "finite"),    # main: NaN out
    ([np.inf, 0, 0, 0], MassError, "finite"),
    ([0, 1.2, -0.2, 0], MassError, ">= 0"),          # main: a negative conflict
    ("ab", MassError, "array of numbers"),            # main: NumPy's "could not convert"
    ([["x", 1, 0, 0]], MassError, "array of numbers"),
    ([0, 1, 0], MassError, "2**n"),
    ([0, 1, 0, 0, 0, 0, 0, 0], MassError, "same last axis"),
    (np.tile([0, 1.0, 0, 0], (3, 1)), GeometryError, "broadcast"),
])
def test_pairwise_algebra_refuses_bad_masses(name, bad, error, words):
    function = getattr(evgrid, name)
    other = np.tile(_GOOD, (2, 1)) if error is GeometryError else _GOOD
    for args in ((bad, other), (other, bad)):
        with pytest.raises(error, match=words.replace("*", r"\*")):
            function(*args)


@pytest.mark.parametrize("bad, words", [([0, 0.5, 0.51, 0], "sum to 1"), ([np.nan, 1, 0, 0],
                                        "finite"), ([0, 1.2, -0.2, 0], ">= 0"), ("x", "numbers")])
def test_unary_algebra_refuses_bad_masses(bad, words):
    with pytest.raises(MassError, match=words):
        evgrid.pignistic(bad)
    with pytest.raises(MassError, match=words):
        evgrid.discount(bad, 0.1)


def test_check_false_skips_only_the_validation(rng):
    from conftest import random_masses

    a, b = random_masses(rng, (64,), 3, empty=True), random_masses(rng, (64,), 3)
    for name in _PAIRWISE:
        checked, unchecked = getattr(evgrid, name)(a, b), getattr(evgrid, name)(a, b, check=False)
        for x, y in zip(np.atleast_1d(checked) if name != "combine_dempster" else checked,
                        np.atleast_1d(unchecked) if name != "combine_dempster" else unchecked):
            np.testing.assert_array_equal(x, y)
    np.testing.assert_array_equal(evgrid.pignistic(a), evgrid.pignistic(a, check=False))
    np.testing.assert_array_equal(evgrid.discount(a, 0.3), evgrid.discount(a, 0.3, check=False))
    # a check-free call on bad masses computes garbage without complaint: that is its contract
    m, _ = evgrid.combine_dempster([0, 0.5, 0.51, 0], [0, 1, 0, 0], check=False)
    assert m.sum() != pytest.approx(1.0)
    with pytest.raises(MassError):
        evgrid.combine_conjunctive([0, 1, 0, 0], [0, 1, 0, 0, 0, 0, 0, 0], check=False)


def test_the_detectors_inner_calls_skip_the_check(monkeypatch):
    """Algorithm 1 validates its inputs once; the algebra inside it runs with check=False."""
    from evgrid import algorithm, belief

    calls = []
    real = belief.validate_masses
    monkeypatch.setattr(belief, "validate_masses", lambda *a, **k: calls.append(1) or real(*a, **k))
    det = evgrid.DynamicGridDetector(evgrid.DetectorParams(alpha_sensors=(0.05, 0.05),
                                                           decision="graded"))
    masses = np.zeros((8, 8, 4))
    masses[..., 3] = 1.0
    det.step([masses, masses])
    det.step([masses, masses])
    assert calls == []
    res = algorithm.algorithm1([masses, masses], masses, alpha_pred=0.2,
                               thresholds=evgrid.paper_thresholds(0.2))
    assert calls == [] and res["state"].shape == (8, 8)


def test_nan_and_inf_masses_into_the_detector_are_mass_errors():
    det = evgrid.DynamicGridDetector(evgrid.DetectorParams(alpha_sensors=(0.05,)))
    for value in (np.nan, np.inf):
        masses = np.zeros((4, 4, 4))
        masses[..., 3] = 1.0
        masses[1, 1, 1] = value
        with pytest.raises(MassError, match="finite"):
            det.step([masses])


# ---- bad recordings: truncated, flipped bytes, empty, wrong topics and types --------------------


def _snan_bag(path):
    from rosbag_factory import LASER_SCAN, scan_msg, typestore_for

    ranges = np.full(50, 1.0, np.float32)
    ranges.view(np.uint32)[5] = 0x7FA00000  # a signalling NaN, as a flipped bit can make
    ts = typestore_for(path)
    return write_recording(path, [("/scan", LASER_SCAN, 5.0 + 0.1 * k, scan_msg(
        ts, 5.0 + 0.1 * k, "laser", ranges, angle_min=-0.25, angle_increment=0.01))
        for k in range(3)])


def test_a_flipped_byte_nan_leaks_no_runtime_warning(tmp_path):
    import warnings

    from evgrid.io import Recording

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # main: "RuntimeWarning: invalid value encountered in cast"
        with Recording(_snan_bag(tmp_path / "snan.bag")) as rec:
            (scan, *_) = rec.read("/scan")
    assert np.isnan(scan.ranges[5]) and np.isfinite(np.delete(scan.ranges, 5)).all()


@pytest.mark.parametrize("content", [b"", b"#ROSBAG V2.0\n", b"\x00" * 64])
def test_empty_and_headless_bags_are_input_errors(tmp_path, capsys, content):
    bag = tmp_path / "empty.bag"
    bag.write_bytes(content)
    assert main(["run", str(bag), "--sensor", "/scan", "--out", str(tmp_path / "o")]) == 2
    _error_line(capsys)
    assert not (tmp_path / "o").exists()


def test_a_bag_without_messages_is_an_input_error(tmp_path, capsys):
    bag = write_recording(tmp_path / "none.bag", [])
    assert main(["run", str(bag), "--sensor", "/scan", "--out", str(tmp_path / "o")]) == 2
    assert "/scan" in _error_line(capsys)


def test_truncated_bags_are_input_errors(tmp_path, small_bag, capsys):
    data = small_bag.read_bytes()
    for keep in (0.1, 0.5, 0.9):
        cut = tmp_path / f"cut{keep}.bag"
        cut.write_bytes(data[: int(len(data) * keep)])
        assert main(["run", str(cut), "--sensor", "/scan", "--odom", "/odom", "--out",
                     str(tmp_path / "o")]) == 2
        _error_line(capsys)


@pytest.mark.parametrize("extra, words", [
    (["--sensor", "/odom"], "nav_msgs/msg/Odometry"),
    (["--sensor", "/tf"], "tf2_msgs/msg/TFMessage"),
    (["--sensor", "/nowhere"], "'/nowhere' is not in small.bag"),
    (["--sensor", "/scan", "--odom", "/scan"], "not nav_msgs/Odometry"),
])
def test_wrong_topics_and_types_are_one_line(tmp_path, small_bag, capsys, extra, words):
    assert main(["run", str(small_bag), *extra, "--out", str(tmp_path / "o")]) == 2
    assert words in _error_line(capsys)


def test_inf_ranges_are_no_returns_and_nan_ranges_no_measurement(tmp_path, capsys):
    from rosbag_factory import LASER_SCAN, scan_msg, typestore_for

    for value, ok in ((np.inf, True), (np.nan, False)):
        path = tmp_path / f"r{value}.bag"
        ts = typestore_for(path)
        write_recording(path, [("/scan", LASER_SCAN, 5.0 + 0.1 * k, scan_msg(
            ts, 5.0 + 0.1 * k, "laser", np.full(50, value), angle_min=-0.25,
            angle_increment=0.01)) for k in range(3)])
        rc = main(["run", str(path), "--sensor", "/scan", "--out", str(tmp_path / f"o{value}")])
        assert rc == (0 if ok else 2)
        if not ok:
            assert "NaN" in _error_line(capsys)


# ---- a fuzz of the readers on mutated bytes of the shared recordings ----------------------------

from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from conftest import SHARED_DATA  # noqa: E402

_FUZZ = settings(max_examples=12, deadline=None, derandomize=True,
                 suppress_health_check=[HealthCheck.function_scoped_fixture,
                                        HealthCheck.too_slow])


def _mutations(size):
    return st.lists(st.tuples(st.integers(0, size - 1), st.integers(0, 7)), min_size=1,
                    max_size=6)


def _mutated(data: bytes, flips) -> bytes:
    out = bytearray(data)
    for position, bit in flips:
        out[position] ^= 1 << bit
    return bytes(out)


def _read_all(path):
    from evgrid.io import Recording

    with Recording(path) as rec:
        for topic, info in rec.topics.items():
            if info.msgtype in evgrid.io.bag.SUPPORTED_TYPES:
                rec.read(topic)
        rec.transforms()


def _outcome(read, path):
    """A result or an EvgridError; anything else (or a warning) fails the fuzz."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        try:
            read(path)
        except EvgridError:
            pass


_BAG = SHARED_DATA / "leg_tracker_benchmarks" / "general_tracking_moving_1_first36s.bag"
_LOG = SHARED_DATA / "carmen" / "intel-corrected.log.gz"


@pytest.mark.realdata
@pytest.mark.skipif(not _BAG.exists(), reason="../shared/data is absent")
@_FUZZ
@given(flips=_mutations(_BAG.stat().st_size if _BAG.exists() else 1))
def test_fuzz_ros1_reader_on_mutated_bytes(tmp_path_factory, flips):
    path = tmp_path_factory.mktemp("fuzz") / "mutated.bag"
    path.write_bytes(_mutated(_BAG.read_bytes(), flips))
    _outcome(_read_all, path)


@pytest.mark.realdata
@pytest.mark.skipif(not _LOG.exists(), reason="../shared/data is absent")
@_FUZZ
@given(flips=_mutations(_LOG.stat().st_size if _LOG.exists() else 1))
def test_fuzz_carmen_reader_on_mutated_bytes(tmp_path_factory, flips):
    from evgrid.io import read_carmen

    path = tmp_path_factory.mktemp("fuzz") / "mutated.log.gz"
    path.write_bytes(_mutated(_LOG.read_bytes(), flips))
    _outcome(lambda p: read_carmen(p, limit=400), path)  # main: zlib.error escaped


@pytest.mark.realdata
@pytest.mark.skipif(not _LOG.exists(), reason="../shared/data is absent")
def test_a_damaged_gzip_stream_is_an_input_error(tmp_path):
    from evgrid.io import read_carmen

    path = tmp_path / "damaged.log.gz"
    path.write_bytes(_mutated(_LOG.read_bytes(), [(1430, 4)]))  # main: zlib.error escaped
    with pytest.raises(InputFormatError, match="invalid distance too far back"):
        read_carmen(path, limit=400)


@pytest.fixture(scope="module")
def mcap_output(tmp_path_factory, small_bag):
    out = tmp_path_factory.mktemp("mcap") / "o"
    assert _run(small_bag, out, "--format", "mcap") == 0
    return (out / "evgrid.mcap").read_bytes()


@_FUZZ
@given(flips=st.lists(st.tuples(st.integers(0, 10**9), st.integers(0, 7)), min_size=1,
                      max_size=6))
def test_fuzz_mcap_reader_on_mutated_bytes(tmp_path_factory, mcap_output, flips):
    path = tmp_path_factory.mktemp("fuzz") / "mutated.mcap"
    path.write_bytes(_mutated(mcap_output, [(p % len(mcap_output), b) for p, b in flips]))
    _outcome(_read_all, path)


# ---- defect 9: evgrid replay publishes a recording's first message ------------------------------


@pytest.mark.parametrize("first_ns", [1_483_992_048_546_396_848, 1_403_201_183_687_882_605])
def test_replay_publishes_the_first_message(tmp_path, first_ns):
    """The shared recordings' first stamps: rebuilt from float seconds they landed 80 and 147 ns
    late, and main never published the first message."""
    rclpy = pytest.importorskip("rclpy")
    from rosbag_factory import LASER_SCAN, scan_msg, typestore_for
    from rosbags.rosbag1 import Writer

    from evgrid.io import Recording
    from evgrid.ros import localhost_environment
    from evgrid.ros.replay import BagPlayer

    path = tmp_path / "exact.bag"
    ts = typestore_for(path)
    with Writer(path) as writer:  # receive times in exact integer nanoseconds
        conn = writer.add_connection("/scan", LASER_SCAN, typestore=ts)
        for k in range(5):
            ns = first_ns + 1_000_000 * k
            msg = scan_msg(ts, ns * 1e-9, "laser", np.ones(10), angle_min=0.0,
                           angle_increment=0.1)
            writer.write(conn, ns, ts.serialize_ros1(msg, LASER_SCAN))
    with Recording(path) as rec:
        start_ns = rec.start_ns
        assert int(round(rec.start_time * 1e9)) != start_ns  # the float is not exact
    saved = dict(os.environ)
    os.environ.update(localhost_environment())
    context = rclpy.context.Context()
    rclpy.init(context=context)
    try:
        node = rclpy.create_node(f"replay_test_{time.monotonic_ns()}", context=context)
        player = BagPlayer(node, path, rate=100.0)
        sent = []
        stats = player.play(on_publish=lambda topic, msg, t: sent.append(msg))
        assert stats.published == {"/scan": 5}
        first = sent[0].header.stamp
        assert first.sec * 1_000_000_000 + first.nanosec == pytest.approx(start_ns, abs=1000)
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)
        os.environ.clear()
        os.environ.update(saved)


# ---- the soak benchmark runs (its figures come from benchmarks/soak.py, not from here) ---------


def _soak_module():
    import importlib.util

    from conftest import REPO

    spec = importlib.util.spec_from_file_location("soak", REPO / "benchmarks" / "soak.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("decision", ["categorical", "graded"])
def test_soak_detector_runs_and_checks_its_sums(decision):
    row = _soak_module().soak_detector(decision, 30, 48)
    assert row["steps"] == 30 and row["sums_within_1e-12"] and row["flagged_cells"] > 0
    # graded: the sampled cells after every step, every cell after every 10th and the last;
    # categorical: every cell after every 100th and the last
    assert row["sample_checks"] == (30 if decision == "graded" else 0)
    assert row["full_checks"] == (4 if decision == "graded" else 2)


def test_soak_node_counts_a_malformed_flood_and_stays_alive():
    pytest.importorskip("rclpy")
    saved = dict(os.environ)
    try:
        result = _soak_module().soak_node(110)
    finally:
        os.environ.clear()
        os.environ.update(saved)
    assert result["alive"] and result["failed"] == 0
    assert result["counted_malformed"] + sum(result["received"].values()) == 110 + 20
    assert set(result["kinds"]) and sum(result["kinds"].values()) == 110
