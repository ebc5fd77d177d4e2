#!/usr/bin/env python3
"""The dashboard in a real browser: nanoloopd on the sim backend (loopback Cyclone config, domain
171), `nanoloop serve` on a free loopback port, Debian's chromium headless driven over the
DevTools protocol (tests/support/cdp.py). The page loads and connects, its traces move, an arm and
a step from the page (confirm dialogs accepted by the test) give the overshoot `nanoloop simulate`
predicts for the config and `nanoloop move` measures, a set-point outside the config's limits
shows the daemon's refusal verbatim (as text), a killed daemon shows LOST. Screenshots go to
OUT_DIR. Skipped, with the reason printed, without chromium, python3-websocket or `nanoloop serve`.
Usage: test_dashboard.py NANOLOOPD NANOLOOP CONFIG_DIR WWW_DIR OUT_DIR"""

import json
import os
import shutil
import signal
import subprocess
import sys
import time
import urllib.request

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", ".."))
from support import nanoloop_test as nt  # noqa: E402

DOMAIN = 171
NAME = "dash"
STEP = 1e-4
# `nanoloop move` on the daemon and `nanoloop simulate` agree within 0.2 % of the step in overshoot
# (the 16-bit sensor's quantum is 0.3 % of it; tests/integration/dds/test_client_dds.cpp).
OVERSHOOT_TOL_PCT = 0.2


def q(sel):
    return "document.querySelector(" + json.dumps(sel) + ")"


_t0 = time.monotonic()


def phase(what):
    print(f"{time.monotonic() - _t0:6.1f} s  {what}", flush=True)


def main():
    daemon_bin, client_bin, config_dir, www_dir, out_dir = sys.argv[1:6]
    try:
        import websocket  # noqa: F401
        from support import cdp
    except ImportError as e:
        nt.skip(f"needs Debian's python3-websocket ({e})")
    chromium = cdp.find_chromium()
    if not chromium:
        nt.skip("no chromium on PATH (Debian package chromium; scripts/deps.sh installs it)")
    env = nt.loopback_env(config_dir)
    probe = nt.run([client_bin, "serve", "--help"], env)
    if probe.returncode != 0 or "--listen" not in probe.stdout:
        nt.skip("this nanoloop has no `serve` verb (the gateway)")
    os.makedirs(out_dir, exist_ok=True)
    cfg = nt.config_copy(config_dir, "fsm-pid-alpha.yaml", NAME, out_dir)
    common = ["--domain", str(DOMAIN), "--daemon", NAME, "--timeout", "10"]
    browser = None
    t_start = time.monotonic()
    try:
        daemon = nt.start_daemon(daemon_bin, client_bin, cfg, DOMAIN, NAME, env,
                                 os.path.join(out_dir, "nanoloopd.log"))
        phase('daemon up')
        port = nt.free_port()
        base = f"http://127.0.0.1:{port}"
        serve_log = open(os.path.join(out_dir, "serve.log"), "w")
        serve = nt.spawn([client_bin, "serve", "--listen", f"127.0.0.1:{port}", "--www", www_dir,
                          "--domain", str(DOMAIN)], env, stdout=serve_log, stderr=subprocess.STDOUT)
        until = time.monotonic() + 10
        while True:
            assert serve.poll() is None, f"nanoloop serve exited {serve.returncode}"
            try:
                with urllib.request.urlopen(base + "/api/setups", timeout=2) as r:
                    if any(s["daemon"] == NAME for s in json.load(r)["setups"]):
                        break
            except OSError:
                pass
            assert time.monotonic() < until, "the gateway does not list the daemon within 10 s"
            time.sleep(0.1)

        phase('gateway lists the daemon')
        shutil.rmtree(os.path.join(out_dir, "profile"), ignore_errors=True)
        browser = cdp.Browser(chromium, os.path.join(out_dir, "profile"),
                              os.path.join(out_dir, "chromium.log"))
        b = browser
        phase('chromium up')
        b.navigate(base + "/")
        # Loads, connects, traces move: the sample counter grows, the drawn window scrolls on
        # (the newest sample drawn is newer), and (below) the step changes what the canvas shows.
        b.wait_for("window.nanoloopStats && nanoloopStats.connected && nanoloopStats.draws > 2", 10,
                   "page connected and drawing")
        canvas = ("[...document.querySelectorAll('#axis-x .scope canvas')]"
                  ".map((c) => c.toDataURL()).join()")
        s0, t0 = b.eval("nanoloopStats.samples"), b.eval("nanoloopStats.last_drawn.t")
        time.sleep(0.5)
        s1, t1 = b.eval("nanoloopStats.samples"), b.eval("nanoloopStats.last_drawn.t")
        assert s1 > s0, f"no samples arrived in 0.5 s ({s0} -> {s1})"
        assert t1 > t0, f"the scope did not scroll in 0.5 s (newest drawn t {t0} -> {t1})"
        # Loop health: both histograms drawn from the daemon's Status bins, every cycle in a bar
        # (the bars' counts add up to the histogram's count), the traces with min/max envelopes.
        b.wait_for("nanoloopStats.histograms.draws > 0 && nanoloopStats.histograms.wake && "
                   "nanoloopStats.histograms.exec", 5, "histograms drawn")
        for k in ("wake", "exec"):
            hist = b.eval(f"nanoloopStats.histograms.{k}")
            assert hist["bins"] > 0 and hist["count"] > 0, (k, hist)
            assert hist["sum"] == hist["count"], (k, hist)
            points = b.eval(f"document.querySelectorAll('#hist-{k} canvas').length")
            assert points > 0, f"no canvas for the {k} histogram"
        assert b.eval("nanoloopStats.envelope") is True, "frames without envelopes (version 2)"
        b.screenshot(os.path.join(out_dir, "1-connected.png"))

        phase('page connected, traces move')
        # Arm from the page: it asks first.
        n_dialogs = len(b.dialogs)
        b.eval(q("#axis-x .arm") + ".click()")
        b.wait_for(q("#axis-x .state") + ".textContent === 'RUNNING'", 10, "x RUNNING after arm")
        assert len(b.dialogs) == n_dialogs + 1 and "Arm axis x" in b.dialogs[-1], b.dialogs

        phase('armed from the page')
        # A step from the page: the overshoot it shows is the one `nanoloop simulate` predicts
        # for this config (the daemon's loop runs the simulator's plant cycle by cycle).
        c0 = b.eval(canvas)
        b.eval(q("#axis-x .step-amp") + f".value = '{STEP}'; " + q("#axis-x .step") + ".click()")
        shown = b.wait_for(q("#axis-x .metrics td[data-key=overshoot_pct]") + "?.dataset.value",
                           15, "the step's overshoot on the page")
        assert "Step axis x" in b.dialogs[-1], b.dialogs
        page_os = float(shown)
        assert b.wait_for(f"({canvas}) !== {json.dumps(c0)}", 5, "the step on the canvas")
        b.screenshot(os.path.join(out_dir, "2-step.png"))
        sim = nt.run([client_bin, "simulate", "--config", cfg, "--trajectory",
                      f"step:amplitude={STEP}", "--duration", "0.1", "--json"], env)
        assert sim.returncode == 0, sim.stderr
        sim_os = json.loads(sim.stdout)["axes"]["x"]["overshoot_pct"]
        assert abs(page_os - sim_os) <= OVERSHOOT_TOL_PCT, (page_os, sim_os)

        phase('step from the page')
        # A set-point outside the config's reference limits [-0.0262, 0.0262]: the daemon
        # refuses; the page shows its message verbatim, as text.
        b.eval(q("#axis-x .sp-value") + ".value = '1'; " + q("#axis-x .setpoint") + ".click()")
        reply = b.wait_for("nanoloopStats.last_reply && nanoloopStats.last_reply.status === 409 && "
                           + q("#axis-x .reply") + ".textContent", 10, "the refusal on the page")
        daemon_msg = b.eval("nanoloopStats.last_reply.body.message")
        assert daemon_msg and daemon_msg in reply, (daemon_msg, reply)
        assert "0.0262" in daemon_msg, daemon_msg  # names the config's limit
        assert b.eval(q("#axis-x .reply") + ".children.length") == 0  # text, no markup
        b.screenshot(os.path.join(out_dir, "3-refused.png"))

        phase('refusal shown')
        # The CLI on the same daemon, after the page (the gateway may hold the control lease:
        # --steal): the same step gives the page's overshoot, the same set-point the same refusal.
        steal = ["--steal", "dashboard test"]
        mv = nt.run([client_bin, "move", "x", f"step:amplitude={STEP}", "--settle", "0.1",
                     "--json"] + common + steal, env)
        assert mv.returncode == 0, mv.stderr
        move_os = json.loads(mv.stdout)["axes"]["x"]["overshoot_pct"]
        print(f"overshoot: page {page_os:.4f} %, nanoloop move {move_os:.4f} %, simulate {sim_os:.4f} %")
        assert abs(page_os - move_os) <= OVERSHOOT_TOL_PCT, (page_os, move_os)
        cli = nt.run([client_bin, "setpoint", "x", "1"] + common + steal, env)
        assert cli.returncode == 1, (cli.returncode, cli.stderr)
        assert daemon_msg in cli.stderr, (daemon_msg, cli.stderr)  # the same judge

        phase('CLI move and set-point')
        # The daemon dies: the page says LOST.
        daemon.send_signal(signal.SIGKILL)
        daemon.wait()
        b.wait_for("nanoloopStats.lost && !document.getElementById('lost').hidden", 15, "LOST shown")
        b.screenshot(os.path.join(out_dir, "4-lost.png"))
        phase('LOST shown')
        errors = [c for c in b.console if c.startswith("exception")]
        assert not errors, errors
    finally:
        if browser:
            browser.close()
        nt.stop_all()
        shutil.rmtree(os.path.join(out_dir, "profile"), ignore_errors=True)
    print(f"ok in {time.monotonic() - t_start:.1f} s; screenshots in {out_dir}")


if __name__ == "__main__":
    main()
