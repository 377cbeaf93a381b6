"""What a SIGKILL costs with rosbags' own rosbag2 writer vs tdct's BagWriter (issue 22 item 5).

Each round starts a child process that writes synthetic messages at a given rate through
one writer (``rosbags.rosbag2.Writer``, storage mcap, its public API: open / add_connection /
write / close; or ``tdct_ros.bag_io.BagWriter`` with the recorder's defaults: 0.1 s / 256 KiB
chunks, fsync, the open chunk flushed when due as the recorder's writer thread does), SIGKILLs it at a random moment 3-6 s in, recovers the file from its complete
chunks (``tdct_ros.bag_repair.reindex`` into another directory) and reports the span of
messages lost: kill time - stamp of the last message recovered (for the slow topic this
includes up to one message period, 0.1 s, in which nothing was sent). No ROS graph needed.

Rates: ``suite`` = the idle suite's recording (issue 21: 534 k messages and 381 MB in 12 min,
~740 msg/s of ~710 B), ``slow`` = a 10 Hz topic of 500 B (e.g. /diagnostics alone).

    .venv/bin/python bench/bench_bag_writers.py [rounds]
"""

from __future__ import annotations

import os
import random
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

RATES = {"suite": (740.0, 710), "slow": (10.0, 500)}

CHILD = r"""
import sys, time
from pathlib import Path
kind, bag, rate, size = sys.argv[1], Path(sys.argv[2]), float(sys.argv[3]), int(sys.argv[4])
payload = b"\x00\x01\x00\x00" + bytes(size - 4)  # CDR header + zeros
if kind == "rosbags":
    from rosbags.rosbag2 import StoragePlugin, Writer
    from tdct_ros.bag_io import typestore
    w = Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP)
    w.open()
    conn = w.add_connection("/tdct/shape/measured", "tdct_msgs/msg/RobotShape",
                            typestore=typestore())
    put = lambda t: w.write(conn, t, payload)
    due = lambda: None  # (its API has no flush: chunks close at 1 MiB)
else:
    from tdct_ros.bag_io import BagWriter
    w = BagWriter(bag)
    w.add_topic("/tdct/shape/measured", "tdct_msgs/msg/RobotShape")
    put = lambda t: w.write("/tdct/shape/measured", t, payload)
    due = w.seconds_to_flush  # the recorder's writer thread wakes for it
print("ready", flush=True)
period, nxt = 1.0 / rate, time.monotonic()
while True:
    put(time.time_ns())
    nxt += period
    while (delay := nxt - time.monotonic()) > 0:
        flush_in = due()
        if flush_in is not None and flush_in < delay:
            time.sleep(flush_in)
            w.maybe_flush()
        else:
            time.sleep(delay)
"""


def one_round(kind: str, rate: float, size: int, tmp: Path, k: int) -> tuple[float, int]:
    from mcap.reader import make_reader  # noqa: PLC0415

    from tdct_ros.bag_repair import reindex  # noqa: PLC0415

    bag = tmp / f"{kind}{k}"
    proc = subprocess.Popen([sys.executable, "-c", CHILD, kind, str(bag), str(rate),
                             str(size)], stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "ready"
    started = time.time_ns()
    time.sleep(3.0 + 3.0 * random.random())
    killed = time.time_ns()
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    try:
        rep = reindex(bag, out=tmp / f"rescued{k}")
    except (OSError, ValueError):
        return (killed - started) / 1e9, 0
    with open(next(rep.bag.glob("*.mcap")), "rb") as fh:
        stamps = [m.log_time for _, _, m in make_reader(fh).iter_messages()]
    if not stamps:  # nothing recovered: the whole run is lost
        return (killed - started) / 1e9, 0
    return (killed - max(stamps)) / 1e9, len(stamps)


def main() -> None:
    rounds = int(sys.argv[1]) if len(sys.argv) > 1 else 5
    with tempfile.TemporaryDirectory() as d:
        for rate_name, (rate, size) in RATES.items():
            for kind in ("tdct", "rosbags"):
                losses, kept = [], []
                for k in range(rounds):
                    loss, n = one_round(kind, rate, size, Path(d), len(kept) + 1000 * (
                        list(RATES).index(rate_name) * 2 + (kind == "rosbags")))
                    losses.append(loss)
                    kept.append(n)
                    print(f"{rate_name:5} {kind:7} round {k}: {n} messages recovered, "
                          f"lost {loss:.3f} s", flush=True)
                print(f"== {rate_name} ({rate:g} msg/s x {size} B) {kind}: SIGKILL loss median "
                      f"{statistics.median(losses):.3f} s, max {max(losses):.3f} s over "
                      f"{rounds} rounds", flush=True)


if __name__ == "__main__":
    main()
