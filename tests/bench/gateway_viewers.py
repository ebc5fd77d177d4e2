#!/usr/bin/python3
"""The gateway's CPU per viewer and the loop's timing with viewers connected (README
"Benchmarks"). nanoloopd on config/fsm-pid-alpha.yaml (50 kHz, 2 axes, the simulated FSM) and
`nanoloop serve` on 127.0.0.1, DDS on loopback, domain 179; per case a fresh daemon and gateway,
SECONDS of viewers, then:
  gateway CPU: utime + stime of `nanoloop serve` over the window (/proc), in % of one core
  loop: the daemon's Status (wake latency and execution time percentiles over its run,
        overruns and telemetry drops during the window)
Run from the repository root after a build:  tests/bench/gateway_viewers.py [SECONDS]
"""
import json
import os
import sys
import threading
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "integration", "gateway"))
import gateway_harness as h  # noqa: E402
import websocket  # noqa: E402  python3-websocket

SECONDS = float(sys.argv[1]) if len(sys.argv) > 1 else 8.0
DOMAIN = 179
CASES = [("no viewer", 0, None), ("1 viewer, default decimation", 1, None),
         ("1 viewer, full rate", 1, 1), ("5 viewers, default decimation", 5, None)]


def cpu_s(pid):
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def viewer(url, stop, counts, i):
    ws = websocket.create_connection(url, timeout=5)
    ws.recv()  # hello
    while not stop.is_set():
        data = ws.recv()
        if isinstance(data, bytes):
            counts[i] += int.from_bytes(data[8:12], "little")
    ws.close()


def case(name, viewers, decimate):
    d = h.Daemon(h.config_copy("fsm-pid-alpha.yaml", "gw-bench"), DOMAIN, "gw-bench")
    assert d.ready(), d.text_log()
    gw = h.Serve(DOMAIN)
    try:
        gw.wait_setups(["gw-bench"])
        url = f"ws://{gw.host}:{gw.port}/ws/telemetry?daemon=gw-bench" + (f"&decimate={decimate}" if decimate else "")
        stop = threading.Event()
        counts = [0] * viewers
        threads = [threading.Thread(target=viewer, args=(url, stop, counts, i)) for i in range(viewers)]
        for t in threads:
            t.start()
        time.sleep(1.0)  # connected and streaming
        s0 = d.status()
        c0, t0, n0 = cpu_s(gw.p.pid), time.monotonic(), sum(counts)
        time.sleep(SECONDS)
        c1, t1, n1 = cpu_s(gw.p.pid), time.monotonic(), sum(counts)
        s1 = d.status()
        stop.set()
        for t in threads:
            t.join()
        return {
            "case": name,
            "gateway_cpu_pct": round(100 * (c1 - c0) / (t1 - t0), 1),
            "samples_per_s_per_viewer": round((n1 - n0) / max(viewers, 1) / (t1 - t0)),
            "overruns": s1["overruns"] - s0["overruns"],
            "telemetry_dropped": s1["telemetry_dropped"] - s0["telemetry_dropped"],
            "wake_p99_us": s1["wake_latency_ns"]["p99"] / 1e3,
            "wake_max_us": s1["wake_latency_ns"]["max"] / 1e3,
            "exec_p99_us": s1["exec_time_ns"]["p99"] / 1e3,
            "cycles": s1["cycles"] - s0["cycles"],
        }
    finally:
        gw.stop()
        d.stop()


if __name__ == "__main__":
    print(f"load average before: {os.getloadavg()[0]:.2f}")
    rows = [case(*c) for c in CASES]
    for r in rows:
        print(json.dumps(r))
    print("| case | gateway CPU (% of a core) | samples/s per viewer | overruns | telemetry dropped | wake p99 / max [us] | exec p99 [us] |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['case']} | {r['gateway_cpu_pct']} | {r['samples_per_s_per_viewer']} | {r['overruns']} | "
              f"{r['telemetry_dropped']} | {r['wake_p99_us']:.1f} / {r['wake_max_us']:.0f} | {r['exec_p99_us']:.1f} |")
    print(f"load average after: {os.getloadavg()[0]:.2f}")
