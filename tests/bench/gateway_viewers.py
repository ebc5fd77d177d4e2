#!/usr/bin/python3
"""The gateway's CPU per viewer and the loop's timing with viewers connected (tests/bench/README.md). nanoloopd on config/fsm-pid-alpha.yaml (50 kHz, 2 axes, the simulated FSM) and
`nanoloop serve` on 127.0.0.1, DDS on loopback, domain 179; per case a fresh daemon and gateway,
SECONDS of viewers (each case as started by default, and with `serve --keep-off-cpu 1`), then:
  gateway CPU: utime + stime of `nanoloop serve` over the window (/proc), in % of one core
  loop: the daemon's Status: overruns and telemetry drops during the window, and wake latency
        and execution time over the window alone, from the difference of its histograms' bins
        (Status.wake_latency_histogram, exec_time_histogram) at the start and the end of it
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
DOMAIN = int(os.environ.get("NANOLOOP_BENCH_DOMAIN", "179"))
# The gateway as started by default, and kept off the loop's CPU (loop.realtime.cpu 1 in the
# config) with `serve --keep-off-cpu 1`.
OFF = ("--keep-off-cpu", "1")
CASES = [("no viewer", 0, None, ()), ("1 viewer, default decimation", 1, None, ()),
         ("1 viewer, full rate", 1, 1, ()), ("5 viewers, default decimation", 5, None, ()),
         ("no viewer, --keep-off-cpu 1", 0, None, OFF),
         ("1 viewer, default decimation, --keep-off-cpu 1", 1, None, OFF),
         ("1 viewer, full rate, --keep-off-cpu 1", 1, 1, OFF),
         ("5 viewers, default decimation, --keep-off-cpu 1", 5, None, OFF)]


def cpu_s(pid):
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def window(h0, h1):
    """The bins recorded between two Status histograms: {lo_ns: (width_ns, count)}."""
    before = {b[0]: b[2] for b in h0["bins"]}
    out = {}
    for lo, width, count in h1["bins"]:
        n = count - before.get(lo, 0)
        if n > 0:
            out[lo] = (width, n)
    return out


def pct_us(bins, p):
    """Nearest-rank percentile of the window's bins: the top of the bin that holds it (us)."""
    total = sum(n for _, n in bins.values())
    if total == 0:
        return 0.0
    rank, seen = max(1, -(-p * total // 100)), 0
    for lo in sorted(bins):
        width, n = bins[lo]
        seen += n
        if seen >= rank:
            return (lo + max(width, 1)) / 1e3
    return 0.0


def viewer(url, stop, counts, frames, i):
    ws = websocket.create_connection(url, timeout=5)
    ws.recv()  # hello
    while not stop.is_set():
        data = ws.recv()
        if isinstance(data, bytes):
            counts[i] += int.from_bytes(data[8:12], "little")
            frames[i] += 1
    ws.close()


def case(name, viewers, decimate, serve_args):
    d = h.Daemon(h.config_copy("fsm-pid-alpha.yaml", "gw-bench"), DOMAIN, "gw-bench")
    assert d.ready(), d.text_log()
    gw = h.Serve(DOMAIN, *serve_args)
    try:
        gw.wait_setups(["gw-bench"])
        url = f"ws://{gw.host}:{gw.port}/ws/telemetry?daemon=gw-bench" + (f"&decimate={decimate}" if decimate else "")
        stop = threading.Event()
        counts, frames = [0] * viewers, [0] * viewers
        threads = [threading.Thread(target=viewer, args=(url, stop, counts, frames, i)) for i in range(viewers)]
        for t in threads:
            t.start()
        time.sleep(1.0)  # connected and streaming
        s0 = d.status()
        c0, t0, n0, f0 = cpu_s(gw.p.pid), time.monotonic(), sum(counts), sum(frames)
        time.sleep(SECONDS)
        c1, t1, n1, f1 = cpu_s(gw.p.pid), time.monotonic(), sum(counts), sum(frames)
        s1 = d.status()
        wake = window(s0["wake_latency_histogram"], s1["wake_latency_histogram"])
        exe = window(s0["exec_time_histogram"], s1["exec_time_histogram"])
        stop.set()
        for t in threads:
            t.join()
        return {
            "case": name,
            "gateway_cpu_pct": round(100 * (c1 - c0) / (t1 - t0), 1),
            "samples_per_s_per_viewer": round((n1 - n0) / max(viewers, 1) / (t1 - t0)),
            "frames_per_s_per_viewer": round((f1 - f0) / max(viewers, 1) / (t1 - t0)),
            "overruns": s1["overruns"] - s0["overruns"],
            "telemetry_dropped": s1["telemetry_dropped"] - s0["telemetry_dropped"],
            "wake_p50_us": pct_us(wake, 50),
            "wake_p99_us": pct_us(wake, 99),
            "wake_max_us": pct_us(wake, 100),
            "exec_p50_us": pct_us(exe, 50),
            "exec_p99_us": pct_us(exe, 99),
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
    print("| case | gateway CPU (% of a core) | samples/s per viewer | frames/s per viewer | overruns | telemetry dropped | wake p50 / p99 / max [us] | exec p50 / p99 [us] |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['case']} | {r['gateway_cpu_pct']} | {r['samples_per_s_per_viewer']} | {r['frames_per_s_per_viewer']} | {r['overruns']} | "
              f"{r['telemetry_dropped']} | {r['wake_p50_us']:.1f} / {r['wake_p99_us']:.1f} / {r['wake_max_us']:.0f} | "
              f"{r['exec_p50_us']:.2f} / {r['exec_p99_us']:.2f} |")
    print(f"load average after: {os.getloadavg()[0]:.2f}")
