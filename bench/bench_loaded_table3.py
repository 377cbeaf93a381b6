"""Table 3 under load: no ok case may be far worse than the same case on a quiet machine.

The load issue 18 names: a second simulated suite on its own domain, and 4 service clients
x N solve_forward requests on the measured suite's model node, while ``tdct-bringup
--experiment table3 --max-cases 45`` runs. Every case of the loaded run is compared with
the same case of a quiet run (``--quiet SUMMARY``, e.g. a ``scripts/run`` summary.csv, or
one run first by this script): an ok case above 3x its quiet RMSE is a wrong result
reported as ok (the figure must be 0); FAILED / suspect cases are listed with reasons.

    .venv/bin/python bench/bench_loaded_table3.py --quiet out/<time>/summary.csv
"""

from __future__ import annotations

import argparse
import csv
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

BIN = Path(sys.executable).parent


def bringup(args: list[str], domain: int, out: Path, **kw) -> subprocess.Popen:
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    return subprocess.Popen([str(BIN / "tdct-bringup"), *args, "--domain-id", str(domain),
                             "--out", str(out)], env=env, text=True, **kw)


def load_clients(domain: int, clients: int, requests: int, stop: threading.Event) -> dict:
    """``clients`` threads x ``requests`` solve_forward calls (rclpy's default client QoS,
    as a user's script would), in this process on ``domain``; the figures when done."""
    import rclpy  # noqa: PLC0415
    from rclpy.executors import SingleThreadedExecutor  # noqa: PLC0415
    from tdct_msgs.srv import SolveForward  # noqa: PLC0415

    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = rclpy.create_node("_bench_load", context=ctx)  # hidden: bringup ignores it
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    spin = threading.Thread(target=ex.spin, daemon=True)
    spin.start()
    figures = {"answered": 0, "timeouts": 0, "latency": []}
    lock = threading.Lock()

    def one(k: int) -> None:
        cli = node.create_client(SolveForward, "/tdct/model/solve_forward")
        while not cli.wait_for_service(timeout_sec=1.0):
            if stop.is_set():
                return
        for i in range(requests):
            if stop.is_set():
                return
            req = SolveForward.Request()
            req.tendon_tensions = [float(i % 10), 0.0, float(k % 3), 0.0]
            req.insertion_depth = 0.001 * (i % 150)
            t0 = time.monotonic()
            done = threading.Event()
            fut = cli.call_async(req)
            fut.add_done_callback(lambda _f, done=done: done.set())
            ok = done.wait(5.0)
            with lock:
                if ok:
                    figures["answered"] += 1
                    figures["latency"].append(time.monotonic() - t0)
                else:
                    figures["timeouts"] += 1

    threads = [threading.Thread(target=one, args=(k,), daemon=True) for k in range(clients)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    ex.shutdown(timeout_sec=2.0)
    node.destroy_node()
    rclpy.try_shutdown(context=ctx)
    return figures


def read(path: Path) -> dict[str, dict]:
    return {r["case_id"]: r for r in csv.DictReader(path.open())}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--quiet", type=Path, help="summary.csv of a quiet run (else one is run)")
    p.add_argument("--max-cases", type=int, default=45)
    p.add_argument("--clients", type=int, default=4)
    p.add_argument("--requests", type=int, default=1000)
    p.add_argument("--domains", type=int, nargs=3, default=(171, 172, 173),
                   help="quiet run, second suite, loaded run")
    args = p.parse_args()
    work = Path(tempfile.mkdtemp(prefix="loaded_table3_"))
    cases = ["--experiment", "table3", "--max-cases", str(args.max_cases)]
    quiet = args.quiet
    if quiet is None:
        print("quiet run ...", flush=True)
        bringup(cases, args.domains[0], work / "quiet", stdout=subprocess.DEVNULL).wait()
        quiet = work / "quiet" / "summary.csv"
    print("second suite + loaded run ...", flush=True)
    second = bringup(["--experiment", "none"], args.domains[1], work / "second",
                     stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    t0 = time.monotonic()
    loaded = bringup(cases, args.domains[2], work / "loaded", stdout=subprocess.PIPE,
                     stderr=subprocess.STDOUT)
    stop = threading.Event()
    figures: dict = {}
    clients = threading.Thread(target=lambda: figures.update(
        load_clients(args.domains[2], args.clients, args.requests, stop)), daemon=True)
    clients.start()
    out, _ = loaded.communicate()
    wall = time.monotonic() - t0
    stop.set()
    clients.join(10.0)
    second.send_signal(signal.SIGINT)
    second.wait(30)
    q, l = read(quiet), read(work / "loaded" / "summary.csv")
    wrong, failed = [], []
    print(f"{'case':<16}{'quiet mm':>10}{'loaded mm':>11}  status")
    for cid, r in l.items():
        qr = q.get(cid)
        qmm = float(qr["rmse"]) * 1e3 if qr else float("nan")
        lmm = float(r["rmse"]) * 1e3
        ok = r["ok"] == "True"
        if ok and lmm > 3 * qmm:
            wrong.append(cid)
        if not ok:
            failed.append((cid, r["message"]))
        print(f"{cid:<16}{qmm:>10.2f}{lmm:>11.2f}  {'ok' if ok else r['message']}")
    lat = sorted(figures.get("latency", [])) or [float("nan")]
    print(f"\nloaded run: {len(l)} cases in {wall:.0f} s, exit {loaded.returncode}; "
          f"{len(l) - len(failed)} ok, {len(failed)} FAILED/suspect; "
          f"ok cases above 3x their quiet RMSE: {len(wrong)} {wrong}")
    print(f"load: {args.clients} clients, {figures.get('answered', 0)} answered, "
          f"{figures.get('timeouts', 0)} timed out (5 s), p50 "
          f"{lat[len(lat) // 2] * 1e3:.0f} ms, p99 {lat[int(0.99 * (len(lat) - 1))] * 1e3:.0f} ms")
    retried = out.count("retry")
    print(f"runner log lines mentioning a retry: {retried}; outputs in {work}")
    return 1 if wrong else 0


if __name__ == "__main__":
    raise SystemExit(main())
