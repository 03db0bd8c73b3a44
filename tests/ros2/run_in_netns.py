"""Runs the three processes of the ROS 2 integration test — the roamfree node, the listener and
the replayer — and collects what they wrote. Meant to run as the only process of a private
network namespace (``unshare -n python run_in_netns.py OUT``): it brings the loopback interface
up, refuses to run if any other interface is up (no traffic may leave the machine), and keeps
DDS discovery on localhost (``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``).

Sequence: node and listener start; the replayer waits for the node's subscriptions and starts
the simulated clock at T0 (now + ``--startup`` s, chosen here and given to all three); when it
has sent everything, the listener and then the node get SIGINT (the node writes its calibrated
configuration). Writes ``OUT/result.json``: the replayer's, the listener's and the node's
outputs, exit codes and log tails.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent


def loopback_only() -> list[str]:
    """Bring ``lo`` up; the names of the other interfaces that are up (must be none)."""
    subprocess.run(["ip", "link", "set", "lo", "up"], check=True)
    shown = subprocess.run(["ip", "-o", "link", "show", "up"], check=True, capture_output=True, text=True).stdout
    names = [line.split(":")[1].strip().split("@")[0] for line in shown.splitlines() if line.strip()]
    return [n for n in names if n != "lo"]


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("out")
    parser.add_argument("--startup", type=float, default=12.0, help="s from now to T0")
    parser.add_argument("--publish-at", default="now")
    args = parser.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    others = loopback_only()
    if others:
        print(f"refusing to run: interfaces other than lo are up here: {others}", file=sys.stderr)
        return 2
    t0 = round(time.time() + args.startup, 3)
    env = dict(os.environ)
    env.update(
        ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
        ROS_DOMAIN_ID="42",
        RMW_IMPLEMENTATION="rmw_fastrtps_cpp",
        ROS_LOG_DIR=str(out / "ros_log"),
        ROAMFREE_TEST_T0=repr(t0),
        ROAMFREE_TEST_PUBLISH_AT=args.publish_at,
        ROAMFREE_TEST_CALIBRATED=str(out / "calibrated.yaml"),
        PYTHONPATH=os.pathsep.join([str(HERE), env.get("PYTHONPATH", "")]),
        PYTHONUNBUFFERED="1",
    )
    py = sys.executable

    def start(name, cmd):
        log = open(out / f"{name}.log", "w")
        return subprocess.Popen(cmd, env=env, stdout=log, stderr=subprocess.STDOUT), log

    node, node_log = start("node", [py, "-m", "roamfree.ros2.node", "--spec", f"{HERE / 'diffdrive.py'}:node_spec"])
    listener, listener_log = start("listener", [py, str(HERE / "listen.py"), "--out", str(out / "listener.json")])
    replay, replay_log = start("replay", [py, str(HERE / "replay.py"), "--out", str(out / "replay.json")])
    codes = {}
    try:
        codes["replay"] = replay.wait(timeout=args.startup + 120.0)
        time.sleep(2.0)  # a few more estimation cycles: the last counts cover every message
        for name, proc in (("listener", listener), ("node", node)):
            proc.send_signal(signal.SIGINT)
            codes[name] = proc.wait(timeout=30.0)
    finally:
        for proc in (replay, listener, node):
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        for log in (node_log, listener_log, replay_log):
            log.close()

    def load(name):
        path = out / name
        return json.loads(path.read_text()) if path.exists() else None

    result = {
        "t0": t0,
        "codes": codes,
        "replay": load("replay.json"),
        "listener": load("listener.json"),
        "calibrated": (out / "calibrated.yaml").read_text() if (out / "calibrated.yaml").exists() else None,
        "logs": {n: (out / f"{n}.log").read_text()[-4000:] for n in ("node", "listener", "replay")},
    }
    (out / "result.json").write_text(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
