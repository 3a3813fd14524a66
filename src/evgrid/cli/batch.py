"""``evgrid batch``: ``evgrid run`` over many recordings, one dask.distributed task each.

The embedded default is a ``LocalCluster`` of ``--workers`` processes on this machine;
``--scheduler ADDRESS`` sends the same tasks to an existing Dask cluster (its workers must see the
inputs and ``--out`` at the same paths: a shared file system). Each recording gets its own output
folder ``DIR/<name>/`` written exactly as ``evgrid run`` writes one. When all are done, every
``objects.csv`` is gathered into ``DIR/objects.parquet`` (column ``recording`` first) and
``DIR/batch.json`` records, per recording, its status, steps, objects, time and error. A failed
recording is recorded and the rest go on; a task whose worker dies is retried by the scheduler
(``distributed.scheduler.allowed-failures``). A second run into the same ``--out`` skips the
recordings already done with the same options, unless ``--force``. Needs ``evgrid[batch]``.
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import io
import json
import os
import sys
import time
from pathlib import Path

from evgrid.errors import EvgridError, ParameterError

BATCH_JSON = "batch.json"
OBJECTS_PARQUET = "objects.parquet"
# evgrid run's own options that a batch sets per recording, not once for all
_PER_RECORDING = ("input", "out", "func", "command")
_BATCH_ONLY = ("inputs", "workers", "scheduler", "force", "worker_memory")


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "batch",
        help="run evgrid run over many recordings on a Dask cluster (local by default)",
        description=__doc__.split("\n\n")[1].replace("``", "'"),
    )
    p.add_argument("inputs", nargs="+", metavar="INPUT",
                   help="recordings, as for evgrid run (.bag, .mcap, ROS2 folder, CARMEN log)")
    p.add_argument("--out", default="evgrid-out/batch", metavar="DIR",
                   help="output folder: DIR/<recording>/, DIR/objects.parquet, DIR/batch.json "
                   "(default evgrid-out/batch)")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="worker processes of the local cluster (default: the machine's cores)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="address of a running Dask scheduler (tcp://host:8786) instead of a "
                   "local cluster")
    p.add_argument("--worker-memory", default="auto", metavar="BYTES",
                   help="memory limit per local worker, e.g. 4GB (default: the machine's memory "
                   "over the workers)")
    p.add_argument("--force", action="store_true",
                   help="rerun recordings that an earlier batch into DIR already did")
    _add_run_options(p)
    p.set_defaults(func=batch)


def _run_parser() -> argparse.ArgumentParser:
    from evgrid.cli import run as run_command

    holder = argparse.ArgumentParser(add_help=False)
    sub = holder.add_subparsers()
    run_command.register(sub)
    return sub.choices["run"]


def _add_run_options(p: argparse.ArgumentParser) -> None:
    """Give ``batch`` every option of ``evgrid run``, from run's own parser (one definition)."""
    group = p.add_argument_group("evgrid run options (applied to every recording)")
    taken = {s for a in p._actions for s in a.option_strings}
    for action in _run_parser()._actions:
        if not action.option_strings or action.dest in ("help", "out"):
            continue
        if set(action.option_strings) & taken:
            continue
        group._add_action(action)


# ---------------------------------------------------------------------------------------------
# one recording: runs on a worker
# ---------------------------------------------------------------------------------------------


def run_recording(input_path: str, out: str, options: dict) -> dict:
    """Run ``evgrid run`` on one recording into ``out``; never raises for a bad recording.

    Returns a dict with ``status`` ("done" or "failed"), ``steps``, ``objects``, ``seconds`` and
    ``error`` (one line, or None).
    """
    run_parser = _run_parser()
    start = time.perf_counter()
    args = argparse.Namespace(**options, input=input_path, out=out)
    record = {"status": "failed", "steps": 0, "objects": 0, "seconds": 0.0, "error": None}
    quiet = io.StringIO()
    try:
        with contextlib.redirect_stdout(quiet), contextlib.redirect_stderr(quiet):
            run_parser.get_default("func")(args)
        summary = json.loads((Path(out) / "run.json").read_text())
        record.update(status="done", steps=int(summary["steps"]),
                      objects=int(sum(summary["objects"].values())))
    except (EvgridError, ValueError, OSError, MemoryError) as err:
        record["error"] = " ".join(str(err).split()) or type(err).__name__
    except Exception as err:  # a bug in one recording must not stop the batch
        record["error"] = f"{type(err).__name__}: {' '.join(str(err).split())}"
    record["seconds"] = round(time.perf_counter() - start, 3)
    return record


# ---------------------------------------------------------------------------------------------
# the batch: runs on the client
# ---------------------------------------------------------------------------------------------


def recording_names(inputs: list[str]) -> list[str]:
    """One output-folder name per input: its file name without the recording suffixes, made
    unique with ``-2``, ``-3``... in input order."""
    names: list[str] = []
    for text in inputs:
        name = Path(text.rstrip("/")).name
        for suffix in (".gz", ".log", ".bag", ".mcap", ".db3"):
            if name.endswith(suffix) and len(name) > len(suffix):
                name = name[: -len(suffix)]
        base, k = name or "recording", 2
        while name in names:
            name, k = f"{base}-{k}", k + 1
        names.append(name)
    return names


def _fingerprint(input_path: str, options: dict) -> str:
    text = json.dumps({"input": str(Path(input_path).resolve()), "options": options},
                      sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _previous(out: Path) -> dict:
    try:
        return {r["name"]: r for r in json.loads((out / BATCH_JSON).read_text())["recordings"]}
    except (OSError, ValueError, KeyError, TypeError):
        return {}


def _client(args):
    try:
        from distributed import Client, LocalCluster
    except ModuleNotFoundError:
        raise ParameterError("evgrid batch needs dask.distributed: pip install 'evgrid[batch]'") \
            from None
    if args.scheduler:
        try:
            return Client(args.scheduler, timeout="10s"), None
        except OSError as err:
            raise ParameterError(f"--scheduler {args.scheduler}: cannot connect ({err})") from None
    workers = args.workers or os.cpu_count() or 1
    if workers < 1:
        raise ParameterError(f"--workers must be >= 1, got {workers}")
    cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                           memory_limit=args.worker_memory, dashboard_address=None,
                           silence_logs=40)
    return Client(cluster), cluster


def batch(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from evgrid.io.files import atomic_write
    from evgrid.io.tables import gather_objects

    inputs = [str(i) for i in args.inputs]
    missing = [i for i in inputs if not Path(i).exists()]
    if missing:
        raise ParameterError(f"input {missing[0]!r} does not exist")
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise ParameterError(f"--out {str(out)!r} exists and is not a folder")
    options = {k: v for k, v in vars(args).items() if k not in _PER_RECORDING + _BATCH_ONLY}
    names = recording_names(inputs)
    previous = {} if args.force else _previous(out)
    out.mkdir(parents=True, exist_ok=True)
    records: dict[str, dict] = {}
    todo = []
    for name, path in zip(names, inputs):
        key = _fingerprint(path, options)
        old = previous.get(name)
        if old and old.get("status") == "done" and old.get("fingerprint") == key \
                and (out / name / "run.json").is_file():
            records[name] = {**old, "skipped": True}
        else:
            todo.append((name, path, key))
    client, cluster = _client(args) if todo else (None, None)
    try:
        if todo:
            from distributed import as_completed

            assert client is not None  # _client() ran: there is work to do
            futures = {
                client.submit(run_recording, path, str((out / name).resolve()), options,
                              key=f"evgrid-run-{name}-{key}", pure=False): (name, path, key)
                for name, path, key in todo
            }
            steps = 0
            bar = tqdm(total=len(futures), desc="evgrid batch", unit="recording",
                       file=sys.stderr, postfix="0 steps")
            for future in as_completed(futures):
                name, path, key = futures[future]
                try:
                    result = future.result()
                except Exception as err:  # the scheduler gave up (worker died too often)
                    result = {"status": "failed", "steps": 0, "objects": 0, "seconds": 0.0,
                              "error": f"task lost: {' '.join(str(err).split())}"}
                steps += result["steps"]
                bar.set_postfix_str(f"{steps} steps")
                bar.update()
                records[name] = {"name": name, "input": path, "fingerprint": key,
                                 "skipped": False, **result}
            bar.close()
    finally:
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()
    ordered = [records[n] for n in names]
    done = [r for r in ordered if r["status"] == "done"]
    rows = gather_objects([(r["name"], out / r["name"] / "objects.csv") for r in done],
                          out / OBJECTS_PARQUET)
    summary = {
        "recordings": ordered,
        "done": len(done),
        "failed": len(ordered) - len(done),
        "skipped": sum(bool(r.get("skipped")) for r in ordered),
        "steps": sum(r["steps"] for r in done),
        "objects": rows,
        "scheduler": args.scheduler or f"LocalCluster({args.workers or os.cpu_count()} workers)",
    }
    atomic_write(out / BATCH_JSON, (json.dumps(summary, indent=2) + "\n").encode())
    for r in ordered:
        if r["status"] != "done":
            print(f"warning: {r['name']} failed: {r['error']}", file=sys.stderr)
    print(f"{summary['done']} of {len(ordered)} recordings done ({summary['skipped']} skipped, "
          f"{summary['failed']} failed), {summary['steps']} steps, {rows} objects; wrote {out}/")
    return 0 if summary["failed"] == 0 else 1
