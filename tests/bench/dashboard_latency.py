#!/usr/bin/env python3
"""Browser frame rate and the latency from a cycle to its point on the dashboard's screen.

Starts nanoloopd (sim backend, config/fsm-pid-alpha.yaml: 2 axes at 50 kHz, loopback Cyclone
config, domain 172), `nanoloop serve` on a free loopback port and Debian's chromium headless, opens
the dashboard and reads window.nanoloopStats for --seconds: every redraw logs the newest sample it
drew (its due_ns, the cycle's deadline on CLOCK_MONOTONIC) and the wall time of the redraw
(Date.now()). On one host CLOCK_MONOTONIC and the wall clock differ by a constant, measured here
(time.time_ns() - time.monotonic_ns()), so latency = redraw wall time - (due_ns + that offset):
the cycle's deadline to the moment the page handed the frame with it to the browser to paint
(the paint itself, one frame later at most, is not in it). Resolution 1 ms (Date.now()).
Also printed: the load average before and after, the CPU (% of one core, /proc) of chromium (all
its processes), `nanoloop serve` and nanoloopd over the window, and how busy the page's main
thread was (DevTools Performance.getMetrics: TaskDuration, ScriptDuration, LayoutDuration).
The triangle is started with `nanoloop move ... --for 0.5 --keep-running`: the move client (a
full-rate telemetry reader) is gone before the window, so it takes no CPU from the path measured.
--cpus 0 runs chromium on CPU 0 only and --keep-off-cpu 1 the gateway off CPU 1 (the loop's CPU,
loop.realtime.cpu 1 in the config).

  tests/bench/dashboard_latency.py build/daemon/nanoloopd build/daemon/nanoloop [--seconds 5]
  tests/bench/dashboard_latency.py --url http://127.0.0.1:8080/   # a gateway already running
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
import urllib.request

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
from support import nanoloop_test as nt  # noqa: E402
from support import cdp  # noqa: E402

ROOT = os.path.abspath(os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", ".."))


def cpu_ticks(pids):
    """utime + stime of these processes (seconds)."""
    total = 0
    for pid in pids:
        try:
            with open(f"/proc/{pid}/stat") as f:
                fields = f.read().rsplit(")", 1)[1].split()
            total += int(fields[11]) + int(fields[12])
        except OSError:
            pass
    return total / os.sysconf("SC_CLK_TCK")


def descendants(root):
    """root and every process below it (chromium's renderer, GPU and utility processes)."""
    children = {}
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                with open(f"/proc/{d}/stat") as f:
                    ppid = int(f.read().rsplit(")", 1)[1].split()[1])
                children.setdefault(ppid, []).append(int(d))
            except (OSError, ValueError):
                pass
    out, todo = [], [root]
    while todo:
        p = todo.pop()
        out.append(p)
        todo += children.get(p, [])
    return out


def pct(v, p):
    v = sorted(v)
    return v[min(len(v) - 1, int(p / 100.0 * len(v)))]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("nanoloopd", nargs="?")
    ap.add_argument("nanoloop", nargs="?")
    ap.add_argument("--url", help="a running gateway: start nothing but the browser")
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--decimate", type=int, default=0, help="ask the gateway for this decimation")
    ap.add_argument("--cpus", help="run chromium on these CPUs only (e.g. 0)")
    ap.add_argument("--keep-off-cpu", help="start the gateway with serve --keep-off-cpu N")
    a = ap.parse_args()
    print(f"load average before: {os.getloadavg()[0]:.2f}")
    chromium = cdp.find_chromium()
    if not chromium:
        sys.exit("no chromium on PATH")
    out = tempfile.mkdtemp(prefix="nanoloop-dash-bench-")
    browser = None
    try:
        url = a.url
        if not url:
            if not (a.nanoloopd and a.nanoloop):
                sys.exit("give NANOLOOPD NANOLOOP, or --url")
            env = nt.loopback_env(os.path.join(ROOT, "config"))
            cfg = nt.config_copy(os.path.join(ROOT, "config"), "fsm-pid-alpha.yaml", "dash-bench", out)
            daemon = nt.start_daemon(a.nanoloopd, a.nanoloop, cfg, 172, "dash-bench", env,
                                     os.path.join(out, "nanoloopd.log"))
            port = nt.free_port()
            gateway = nt.spawn([a.nanoloop, "serve", "--listen", f"127.0.0.1:{port}", "--www",
                      os.path.join(ROOT, "daemon/gateway/www"), "--domain", "172"]
                               + (["--keep-off-cpu", a.keep_off_cpu] if a.keep_off_cpu else []), env,
                     stdout=open(os.path.join(out, "serve.log"), "w"), stderr=subprocess.STDOUT)
            url = f"http://127.0.0.1:{port}/"
            until = time.monotonic() + 10
            while time.monotonic() < until:
                try:
                    with urllib.request.urlopen(url + "api/setups", timeout=2) as r:
                        if json.load(r)["setups"]:
                            break
                except OSError:
                    time.sleep(0.1)
            # the daemon's axes armed and a triangle running: the traces move
            nt.run([a.nanoloop, "arm", "all", "--domain", "172", "--daemon", "dash-bench"], env)
            nt.run([a.nanoloop, "move", "x", "triangle:amplitude=1e-4,freq=5", "--for", "0.5",
                    "--keep-running", "--domain", "172", "--daemon", "dash-bench"], env)
        mask = os.sched_getaffinity(0)
        if a.cpus:
            os.sched_setaffinity(0, {int(c) for c in a.cpus.split(",")})  # chromium inherits it
        browser = cdp.Browser(chromium, os.path.join(out, "profile"), os.path.join(out, "chromium.log"))
        os.sched_setaffinity(0, mask)
        browser.navigate(url)
        browser.wait_for("window.nanoloopStats && nanoloopStats.draws > 10", 15)
        time.sleep(1.0)
        offset_ns = time.time_ns() - time.monotonic_ns()
        browser.call("Performance.enable")
        metrics = lambda: {m["name"]: m["value"] for m in browser.call("Performance.getMetrics")["metrics"]}
        procs = {"chromium": descendants(browser.proc.pid)}
        if not a.url:
            procs["nanoloop serve"] = [gateway.pid]
            procs["nanoloopd"] = [daemon.pid]
        m0, c0, w0 = metrics(), {k: cpu_ticks(v) for k, v in procs.items()}, time.monotonic()
        s0 = browser.eval("({ms: nanoloopStats.draw_ms_total, draws: nanoloopStats.draws, rafs: nanoloopStats.rafs, samples: nanoloopStats.samples, t: performance.now()})")
        time.sleep(a.seconds)
        offset_ns = (offset_ns + time.time_ns() - time.monotonic_ns()) // 2
        s1 = browser.eval("({ms: nanoloopStats.draw_ms_total, draws: nanoloopStats.draws, rafs: nanoloopStats.rafs, samples: nanoloopStats.samples, t: performance.now(), fd: nanoloopStats.frames_dropped, lost: nanoloopStats.samples_lost})")
        m1, c1, w1 = metrics(), {k: cpu_ticks(v) for k, v in procs.items()}, time.monotonic()
        log = browser.eval("nanoloopStats.draw_log")
        arrive = browser.eval("nanoloopStats.arrive_log || []")
        dt = (s1["t"] - s0["t"]) / 1000.0
        cut = time.time() * 1000 - a.seconds * 1000
        lat_ms = [(d["wall_ms"] * 1e6 - (d["due_ns"] + offset_ns)) / 1e6 for d in log if d["wall_ms"] >= cut]
        print(f"browser: {(s1['rafs'] - s0['rafs']) / dt:.1f} animation frames/s, "
              f"{(s1['draws'] - s0['draws']) / dt:.1f} redraws/s "
              f"({(s1['ms'] - s0['ms']) / max(1, s1['draws'] - s0['draws']):.1f} ms of script each), "
              f"{(s1['samples'] - s0['samples']) / dt:.0f} samples/s received, "
              f"frames dropped by the gateway for it {s1['fd']}, samples lost {s1['lost']}")
        arr_ms = [(d["wall_ms"] * 1e6 - (d["due_ns"] + offset_ns)) / 1e6 for d in arrive if d["wall_ms"] >= cut]
        if arr_ms:
            print(f"cycle -> frame in the page (daemon, DDS, gateway, socket) over {len(arr_ms)} frames: "
                  f"p50 {pct(arr_ms, 50):.1f} ms, p99 {pct(arr_ms, 99):.1f} ms, max {max(arr_ms):.1f} ms")
        print("CPU over the window (% of one core): " + ", ".join(
            f"{k} {100 * (c1[k] - c0[k]) / (w1 - w0):.1f}" for k in procs if procs[k]))
        print("page main thread busy (% of the window): " + ", ".join(
            f"{k} {100 * (m1[k] - m0[k]) / (w1 - w0):.1f}"
            for k in ("TaskDuration", "ScriptDuration", "LayoutDuration", "RecalcStyleDuration")))
        if lat_ms:
            print(f"cycle -> screen latency over {len(lat_ms)} redraws: p50 {pct(lat_ms, 50):.1f} ms, "
                  f"p99 {pct(lat_ms, 99):.1f} ms, max {max(lat_ms):.1f} ms (goal < 100 ms)")
    finally:
        if browser:
            browser.close()
        nt.stop_all()
        print(f"load average after: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
