#!/usr/bin/env python3
"""The dashboard in a real browser: nanoloopd on the sim backend (loopback Cyclone config, domain
171), `nanoloop serve` on a free loopback port, Debian's chromium headless driven over the
DevTools protocol (tests/support/cdp.py). The page loads and connects, its traces move, an arm and
the axis panel shows the config's controller
parameters with units and its limits, the design view draws Bode and step (and overlays an
identification file), a record click downloads an HDF5 file that h5py reads, a step from the page
(confirm dialogs accepted by the test) give the overshoot `nanoloop simulate`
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


def design_view(b, cfg_path, out_dir):
    """The axis panel shows the config's parameters with their units and its limits; the design
    view draws the Bode plot and the step; an identification file (`nanoloop identify --save`'s
    format, written here from the config's plant) overlays its measured and fitted plant."""
    import math
    import yaml
    with open(cfg_path) as f:
        cfg = yaml.safe_load(f)
    ax = cfg["axes"][0]
    ctl, lim = ax["controller"], ax["limits"]
    td = lambda key: q(f"#axis-x .params td[data-key='{key}']")  # noqa: E731
    b.wait_for(td("fc-hz") + " !== null", 10, "the controller's parameters in the axis panel")
    for key, unit in (("plant-gain", ""), ("plant-w0", "rad/s"), ("plant-zeta", ""), ("delay", "s"),
                      ("fc-hz", "Hz"), ("alpha", ""), ("i-taming-hz", "Hz")):
        assert float(b.eval(td(key) + ".dataset.value")) == float(ctl[key]), key
        assert b.eval(td(key) + ".dataset.unit") == unit, key
        shown = b.eval(td(key) + ".textContent")
        assert shown.endswith(" " + unit) if unit else not shown.endswith(" "), (key, shown)
    for key, value, unit in (("reference min", lim["reference"][0], "rad"),
                             ("reference max", lim["reference"][1], "rad"), ("slew", lim["slew"], "rad/s"),
                             ("output min", lim["output"][0], "A"), ("output max", lim["output"][1], "A"),
                             ("following error", lim["following-error"], "rad"),
                             ("saturation time", lim["saturation-time"], "s")):
        assert float(b.eval(td(key) + ".dataset.value")) == float(value), key
        assert b.eval(td(key) + ".dataset.unit") == unit, key
    # Bode and step drawn: series with points, canvases that are not blank.
    b.wait_for("nanoloopStats.bode.x && nanoloopStats.bode.x.points > 50", 10, "the Bode data")
    for plot in ("bode-mag", "bode-phase", "step-plot"):
        blank = b.eval(f"(() => {{ const c = {q('#axis-x .' + plot + ' canvas')}; const e = "
                       "document.createElement('canvas'); e.width = c.width; e.height = c.height; "
                       "return c.toDataURL() === e.toDataURL(); })()")
        assert blank is False, plot
    margins = b.eval(q("#axis-x .margins") + ".textContent")
    assert margins.startswith("stable; phase margin"), margins
    # The identification file: the plant of the config's numbers (paper 000 eq (1) with the
    # dead time of eq (8)) as the fitted model, and as "measured" lines.
    K, w0, z, T = ctl["plant-gain"], ctl["plant-w0"], ctl["plant-zeta"], ctl["delay"]
    freq = [10.0 * 1.3 ** k for k in range(20)]
    re, im = [], []
    for fh in freq:
        s = 1j * 2 * math.pi * fh
        p = K * w0 / (s * s + 2 * z * w0 * s + w0 * w0) * complex(math.cos(-2 * math.pi * fh * T),
                                                                  math.sin(-2 * math.pi * fh * T))
        re.append(p.real)
        im.append(p.imag)
    model = {"kind": "second-order", "plant-gain": K, "plant-w0": w0, "plant-zeta": z, "delay": T,
             "axis": "x", "rate_hz": cfg["loop"]["rate-hz"], "units": {"input": "A", "output": "rad"},
             "frf": {"freq_hz": freq, "re": re, "im": im}}
    path = os.path.join(out_dir, "model.json")
    with open(path, "w") as f:
        json.dump(model, f)
    root = b.call("DOM.getDocument")["root"]["nodeId"]
    node = b.call("DOM.querySelector", {"nodeId": root, "selector": "#axis-x .ident-file"})["nodeId"]
    b.call("DOM.setFileInputFiles", {"nodeId": node, "files": [path]})
    names = b.wait_for("Array.isArray(nanoloopStats.ident.x) && nanoloopStats.ident.x", 10,
                       "the identification overlay")
    assert names == ["P measured", "P fitted (second-order)"], names
    series = b.eval("nanoloopStats.bode.x.series")
    assert "P measured" in series and "P fitted (second-order)" in series, series
    b.eval(q("#axis-x .margins") + ".scrollIntoView()")
    b.screenshot(os.path.join(out_dir, "1b-design.png"))
    b.eval("window.scrollTo(0, 0)")


def record_from_page(b, cfg_path, out_dir):
    """A record click: the gateway records 0.2 s at decimate 10, the page downloads the HDF5
    file, h5py reads it: the config's rate, the samples, units and the controller's parameters."""
    import h5py
    import yaml
    with open(cfg_path) as f:
        cfg = yaml.safe_load(f)
    rate = float(cfg["loop"]["rate-hz"])
    downloads = os.path.join(out_dir, "downloads")
    shutil.rmtree(downloads, ignore_errors=True)
    os.makedirs(downloads)
    b.call("Browser.setDownloadBehavior", {"behavior": "allow", "downloadPath": downloads})
    b.eval("document.getElementById('rec-seconds').value = '0.2'; "
           "document.getElementById('rec-decimate').value = '10'; "
           "document.getElementById('rec-start').click()")
    rec = b.wait_for("nanoloopStats.record && ['downloaded', 'failed'].includes(nanoloopStats.record.state) "
                     "&& nanoloopStats.record", 15, "the recording downloaded")
    assert rec["state"] == "downloaded", rec
    path = os.path.join(downloads, rec["name"])
    until = time.monotonic() + 5
    while not (os.path.exists(path) and os.path.getsize(path) == rec["bytes"]):
        assert time.monotonic() < until, (os.listdir(downloads), rec)
        time.sleep(0.1)
    with h5py.File(path, "r") as f:
        assert f.attrs["rate_hz"] == rate
        assert f.attrs["decimate"] == 10
        n = len(f["seq"])
        assert f.attrs["samples"] == n and n > 0
        assert (f["seq"][:] % 10 == 0).all()
        if f.attrs["lost_samples"] == 0:  # a loaded machine loses telemetry: counted, then
            assert n == round(0.2 * rate / 10), n
        assert f["x"]["measurement"].attrs["unit"] == "rad"
        assert f["x"].attrs["parameter.fc-hz"] == float(cfg["axes"][0]["controller"]["fc-hz"])
    b.screenshot(os.path.join(out_dir, "1c-recorded.png"))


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
        design_view(b, cfg, out_dir)
        phase('axis panel, design view, identification overlay')
        record_from_page(b, cfg, out_dir)
        phase('HDF5 recorded from the page')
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
