"""Delivery of the ``evgrid-ros`` node's outputs to a default-configured subscriber (issue 10).

::

    python benchmarks/ros_delivery.py [--rates 1 4] [--duration 16] [--load 0]
                                      [--grid-depth N] [--queue-size N]
                                      [--listener-profile localhost|none]

The node (``python -m evgrid.ros`` with ``examples/ros/evgrid.params.yaml``, plus
``grid_depth:=N`` when given) runs in one process, a listener in another, and this process
replays the two-laser recording (``../shared/data/obstacle_detector/scans_demo.bag``) at each
rate. The listener subscribes to the five output topics (``/evgrid/state``,
``/evgrid/recently_occupied``, ``/evgrid/recently_free``, ``/evgrid/objects``, ``/evgrid/tracks``)
as a plain subscriber does: reliable, volatile, keep last ``--listener-depth`` (default 500, as
``tests/test_ros.py``'s listener: deep enough that its own executor falling behind loses
nothing, so what is missing was lost between the processes), and Fast DDS's default socket
buffers (no buffer setting on its side). ``--listener-profile localhost`` gives it evgrid's
loopback profile (``fastdds_localhost.xml``: UDPv4 on 127.0.0.1, no buffer sizes), ``none`` no
XML profile at all (Fast DDS's builtin transports: shared memory and UDPv4). For each pass it
prints, per topic, the distinct stamps received against the messages the node says it published
(``evgrid/status``).
``--load N`` keeps N busy-looping processes running during the passes (a loaded machine).
``--queue-size N`` sets the node's ``queue_size`` (default: the example's). Each pass also
reports the node's own counters over it (``evgrid/status``: ``sets``, ``processed``,
``dropped``) and its latency from a complete set to its published outputs (``latency_ms``,
over the node's last 1000 sets: give one rate per run for a pass's own).
All DDS traffic stays on 127.0.0.1 (``evgrid.ros.localhost_environment``).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "src"))

BAG = REPO.parent / "shared" / "data" / "obstacle_detector" / "scans_demo.bag"
PARAMS_FILE = REPO / "examples" / "ros" / "evgrid.params.yaml"
GRID_TOPICS = ("/evgrid/state", "/evgrid/recently_occupied", "/evgrid/recently_free")
MARKER_TOPICS = ("/evgrid/objects", "/evgrid/tracks")
TOPICS = GRID_TOPICS + MARKER_TOPICS


def listen(depth: int) -> int:
    """The listener process: counts stamps per topic; stdin ``report`` prints and clears them."""
    import rclpy
    from nav_msgs.msg import OccupancyGrid
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import String
    from visualization_msgs.msg import MarkerArray

    from evgrid.ros.convert import time_to_seconds

    rclpy.init()
    node = rclpy.create_node("evgrid_delivery_listener")
    lock = threading.Lock()
    stamps: dict[str, set] = {t: set() for t in TOPICS}
    status: list = [None]
    qos = QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE)

    def on_message(topic):
        def callback(msg):
            header = msg.header if hasattr(msg, "header") else (
                msg.markers[0].header if msg.markers else None)
            if header is not None:
                with lock:
                    stamps[topic].add(round(time_to_seconds(header.stamp), 6))
        return callback

    subs = [node.create_subscription(OccupancyGrid, t, on_message(t), qos) for t in GRID_TOPICS]
    subs += [node.create_subscription(MarkerArray, t, on_message(t), qos) for t in MARKER_TOPICS]

    def on_status(msg):
        status[0] = json.loads(msg.data)

    subs.append(node.create_subscription(String, "/evgrid/status", on_status, 10))
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    for line in sys.stdin:
        command = line.strip()
        if command == "connected":
            ok = all(s.get_publisher_count() > 0 for s in subs)
            print(json.dumps({"connected": ok}), flush=True)
        elif command == "report":
            with lock:
                out = {"received": {t: sorted(v) for t, v in stamps.items()},
                       "status": status[0]}
                for v in stamps.values():
                    v.clear()
            print(json.dumps(out), flush=True)
        elif command == "quit":
            break
    executor.shutdown()
    spinner.join(timeout=5.0)
    node.destroy_node()
    rclpy.shutdown()
    return 0


def _ask(proc, command: str) -> dict:
    proc.stdin.write(command + "\n")
    proc.stdin.flush()
    return json.loads(proc.stdout.readline())


def measure(args) -> dict:
    import rclpy

    from evgrid.ros import localhost_environment
    from evgrid.ros.replay import BagPlayer

    env = localhost_environment()
    listener_env = dict(env)
    if args.listener_profile == "none":
        listener_env.pop("FASTDDS_DEFAULT_PROFILES_FILE")
    node_cmd = [sys.executable, "-m", "evgrid.ros", "--ros-args", "--params-file",
                str(PARAMS_FILE)]
    if args.grid_depth is not None:
        node_cmd += ["-p", f"grid_depth:={args.grid_depth}"]
    if args.queue_size is not None:
        node_cmd += ["-p", f"queue_size:={args.queue_size}"]
    node = subprocess.Popen(node_cmd, env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    listener = subprocess.Popen(
        [sys.executable, __file__, "--listen", "--listener-depth", str(args.listener_depth)],
        env=listener_env, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    os.environ.clear()
    os.environ.update(env)
    rclpy.init()
    player_node = rclpy.create_node("evgrid_delivery_player")
    load: list = []
    results = {"command": "python benchmarks/ros_delivery.py " + " ".join(sys.argv[1:]),
               "grid_depth": args.grid_depth, "queue_size": args.queue_size,
               "listener_profile": args.listener_profile,
               "listener_depth": args.listener_depth, "load": args.load, "passes": []}
    try:
        players = [BagPlayer(player_node, BAG, rate=rate, duration=args.duration)
                   for rate in args.rates]
        if not players[0].wait_for_subscribers(60.0):
            raise SystemExit("the node did not subscribe within 60 s")
        deadline = time.monotonic() + 30
        while not _ask(listener, "connected")["connected"]:
            if time.monotonic() > deadline:
                raise SystemExit("the listener did not connect within 30 s")
            time.sleep(0.2)
        time.sleep(1.0)
        load = [subprocess.Popen([sys.executable, "-c", "while 1: pass"])
                for _ in range(args.load)]
        _ask(listener, "report")  # clears what came before the first pass
        before: dict = {}
        counted: dict = {}
        for rate, player in zip(args.rates, players):
            stats = player.play()
            time.sleep(3.0)  # the last steps, their repairs, a status message
            report = _ask(listener, "report")
            status = report["status"] or {}
            published = status.get("published", {})
            row = {"rate": rate, "front_scans": stats.published.get("/front_scan", 0),
                   "node": {k: status.get(k, 0) - counted.get(k, 0)
                            for k in ("sets", "processed", "dropped")},
                   "latency_ms": status.get("latency_ms"), "topics": {}}
            counted = status
            for topic in TOPICS:
                sent = published.get(topic, 0) - before.get(topic, 0)
                got = len(report["received"][topic])
                row["topics"][topic] = {"received": got, "published": sent}
            before = published
            results["passes"].append(row)
            print(json.dumps(row), flush=True)
    finally:
        for proc in load:
            proc.kill()
            proc.wait()
        player_node.destroy_node()
        rclpy.shutdown()
        try:
            _ask(listener, "quit")
        except (BrokenPipeError, ValueError):
            pass
        listener.wait(timeout=20)
        node.send_signal(2)
        try:
            node.wait(timeout=20)
        except subprocess.TimeoutExpired:
            node.kill()
            node.wait()
    return results


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rates", type=float, nargs="+", default=[1.0, 4.0])
    parser.add_argument("--duration", type=float, default=16.0,
                        help="recording seconds per pass (default 16)")
    parser.add_argument("--load", type=int, default=0, help="busy processes during the passes")
    parser.add_argument("--grid-depth", type=int, default=None,
                        help="the node's grid_depth parameter (default: the node's default)")
    parser.add_argument("--queue-size", type=int, default=None,
                        help="the node's queue_size parameter (default: the example's)")
    parser.add_argument("--listener-profile", choices=("localhost", "none"), default="localhost")
    parser.add_argument("--listener-depth", type=int, default=500)
    parser.add_argument("--listen", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--out", type=Path, default=None, help="also write the JSON here")
    args = parser.parse_args(argv)
    if args.listen:
        return listen(args.listener_depth)
    results = measure(args)
    if args.out:
        args.out.write_text(json.dumps(results, indent=1) + "\n")
    lost = sum(t["published"] - t["received"] for p in results["passes"]
               for t in p["topics"].values())
    print(f"lost: {lost}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
