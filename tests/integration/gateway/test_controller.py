#!/usr/bin/env python3
"""The gateway's controller and record endpoints against nanoloopd on the simulated FSM
(config/fsm-pid-alpha.yaml), over loopback. ctest runs one test per process:
    test_controller.py TestName
Domain ids: 188-191 (one per test).

What the daemon runs (its AxisInfo topic) is checked against the config the test reads itself:
the parameters and limits are the YAML's numbers, and the published coefficients, around the
plant of the config's own parameters (paper 000 eq (1) with the dead time of eq (8), plus the
hold's half sample), give the loop gain the gateway's Bode shows and the crossover the design
targets (fc-hz). The HDF5 file recorded from the page is read back with h5py."""

import json
import math
import os
import sys
import time
import unittest
import urllib.request

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import gateway_harness as h  # noqa: E402

try:
    import h5py
    import numpy as np
    import yaml
except ImportError as e:
    print(f"SKIP: needs Debian's python3-h5py, python3-numpy and python3-yaml ({e})")
    sys.exit(77)

FSM = "fsm-pid-alpha.yaml"


def fsm_config():
    with open(os.path.join(h.CONFIG_DIR, FSM)) as f:
        return yaml.safe_load(f)


def axis_config(cfg, name):
    return next(a for a in cfg["axes"] if a["name"] == name)


def controller_response(co, f_hz):
    """-(C (zI - A)^-1 B[:, 1] + D[1]) at z = exp(j w dt): the feedback part Cy of u = Cr r - Cy y
    of the published block (daemon/dds/README.md "Topics": AxisInfo)."""
    n = co["order"]
    A = np.array(co["A"], dtype=float).reshape(n, n)
    B = np.array(co["B"], dtype=float).reshape(n, 2)
    C = np.array(co["C"], dtype=float).reshape(1, n)
    D = co["D"]
    out = []
    for f in f_hz:
        z = np.exp(1j * 2 * math.pi * f * co["dt_s"])
        out.append(-((C @ np.linalg.solve(z * np.eye(n) - A, B[:, 1]))[0] + D[1]))
    return np.array(out)


def config_plant(c, f_hz, dt_s):
    """Paper 000 eq (1) with the dead time of eq (8), P = K w0 / (s^2 + 2 zeta w0 s + w0^2)
    e^{-T s}, from the config's controller keys, seen through the DAC's hold: e^{-s dt/2} (its
    half-sample lag; DESIGN.md "Discretization") times its sinc magnitude."""
    K, w0, z, T = c["plant-gain"], c["plant-w0"], c["plant-zeta"], c.get("delay", 0.0)
    s = 1j * 2 * math.pi * np.asarray(f_hz)
    w = 2 * math.pi * np.asarray(f_hz)
    hold = np.sinc(w * dt_s / (2 * math.pi)) * np.exp(-s * dt_s / 2)
    return K * w0 / (s * s + 2 * z * w0 * s + w0 * w0) * np.exp(-s * T) * hold


def paper_pid_alpha(c, f_hz):
    """Paper 000's PID-alpha from the config's keys, eqs (3)-(7): kp = 1 / (alpha |P(j wc)|),
    kd = kp alpha / wc, ki = kp wc / alpha^2, the D action tamed at wt = alpha wc, the I action
    tamed at i-taming-hz (section III-B): C(s) = kp + ki / (s + w_ti) + kd s / (s / wt + 1)."""
    wc, alpha = 2 * math.pi * c["fc-hz"], c["alpha"]
    K, w0, z = c["plant-gain"], c["plant-w0"], c["plant-zeta"]
    p_wc = abs(K * w0 / ((1j * wc) ** 2 + 2 * z * w0 * 1j * wc + w0 * w0))
    kp = 1 / (alpha * p_wc)
    kd, ki, wt = kp * alpha / wc, kp * wc / alpha ** 2, alpha * wc
    w_ti = 2 * math.pi * c.get("i-taming-hz", 0.0)
    s = 1j * 2 * math.pi * np.asarray(f_hz)
    return kp + ki / (s + w_ti) + kd * s / (s / wt + 1)


def paper_crossover_hz(c):
    """Where |P C| of the config's plant and paper 000's controller crosses 1 (bisection)."""
    f = np.logspace(1, 4, 3001)
    mag = np.abs(config_plant(c, f, 0.0) * paper_pid_alpha(c, f))
    k = int(np.argmax(mag < 1))
    lo, hi = f[k - 1], f[k]
    for _ in range(60):
        mid = math.sqrt(lo * hi)
        if abs(config_plant(c, [mid], 0.0)[0] * paper_pid_alpha(c, [mid])[0]) > 1:
            lo = mid
        else:
            hi = mid
    return lo


class Setup(unittest.TestCase):
    DOMAIN = 0
    NAME = "gw-info"

    def setUp(self):
        self.cfg = fsm_config()
        self.d = h.Daemon(h.config_copy(FSM, self.NAME), self.DOMAIN, self.NAME)
        self.assertTrue(self.d.ready(), self.d.text_log())
        self.gw = h.Serve(self.DOMAIN)
        self.assertIsNotNone(self.gw.url, "serve printed: " + self.gw.first_line)
        self.gw.wait_setups([self.NAME])

    def tearDown(self):
        out, err = self.gw.stop()
        self.d.stop()
        print("serve stdout:", out, "\nserve stderr:", err)

    def api(self, *parts):
        return "/api/setups/" + "/".join([self.NAME, *parts])

    def controller(self, axis, min_revision=1, timeout=5):
        until = time.monotonic() + timeout
        while True:
            code, j = self.gw.get(self.api("axes", axis, "controller"))
            if code == 200 and j["revision"] >= min_revision:
                return j
            if time.monotonic() > until:
                raise AssertionError(f"no controller info of revision >= {min_revision}: {code} {j}")
            time.sleep(0.05)


class ControllerInfo(Setup):
    DOMAIN = 188

    def test(self):
        j = self.controller("x")
        ax = axis_config(self.cfg, "x")
        c = ax["controller"]
        # The parameters are the YAML's, under its keys, with the units README's configuration
        # section gives them.
        self.assertEqual(j["method"], c["method"])
        params = {p["key"]: p for p in j["parameters"]}
        for key, unit in (("plant-gain", ""), ("plant-w0", "rad/s"), ("plant-zeta", ""),
                          ("delay", "s"), ("fc-hz", "Hz"), ("alpha", ""), ("i-taming-hz", "Hz")):
            self.assertEqual(params[key]["value"], float(c[key]), key)
            self.assertEqual(params[key]["unit"], unit, key)
        self.assertEqual(params["prewarp-hz"]["value"], 0.0)  # not in the YAML: plain Tustin
        # The limits are the YAML's; the units the sim FSM's channels (angle rad, current A).
        lim, cl = j["limits"], ax["limits"]
        self.assertEqual([lim["reference_min"], lim["reference_max"]], cl["reference"])
        self.assertEqual(lim["slew_per_s"], cl["slew"])
        self.assertEqual([lim["output_min"], lim["output_max"]], cl["output"])
        self.assertEqual(lim["following_error_max"], cl["following-error"])
        self.assertEqual(lim["saturation_max_s"], cl["saturation-time"])
        self.assertEqual((j["sensor_unit"], j["actuator_unit"]), ("rad", "A"))
        rate = float(self.cfg["loop"]["rate-hz"])
        self.assertEqual(j["rate_hz"], rate)
        co = j["coefficients"]
        self.assertAlmostEqual(co["dt_s"], 1.0 / rate, delta=1e-15)
        self.assertEqual(j["filters"], [])  # the config has none
        self.assertEqual(j["plant"]["kind"], "second-order")

        # The controller's Bode is the published coefficients' (computed here with numpy).
        b = j["bode"]
        f = np.array(b["f_hz"])
        cy = controller_response(co, f)
        np.testing.assert_allclose(b["controller_mag_db"], 20 * np.log10(np.abs(cy)), atol=1e-6)
        ph = np.unwrap(np.angle(cy)) * 180 / math.pi
        ph += 360 * round((b["controller_phase_deg"][0] - ph[0]) / 360)
        np.testing.assert_allclose(b["controller_phase_deg"], ph, atol=1e-6)
        # The loop gain is the coefficients around the config's plant. Below a tenth of Nyquist
        # the hold's lag and sinc describe the sampled plant to a few hundredths of a dB.
        low = f <= rate / 20
        L = config_plant(c, f[low], co["dt_s"]) * cy[low]
        np.testing.assert_allclose(np.array(b["loop_mag_db"])[low], 20 * np.log10(np.abs(L)),
                                   atol=0.05)
        dph = np.array(b["loop_phase_deg"])[low] - np.unwrap(np.angle(L)) * 180 / math.pi
        dph = (dph + 180) % 360 - 180
        self.assertLess(np.max(np.abs(dph)), 0.5)
        # The published controller is paper 000's PID-alpha of the config's keys (Tustin at
        # 50 kHz: within 1 % below a twentieth of the rate).
        np.testing.assert_allclose(np.abs(cy[low]), np.abs(paper_pid_alpha(c, f[low])), rtol=0.01)
        # The gain crossover: where this test's |L| crosses 1 (interpolated on the gateway's
        # grid), the gateway's analysis of the sampled loop, and the crossover of the paper's
        # continuous design on the config's plant agree (eq (4) fixes kp, not the crossover:
        # 424.6 Hz for fc-hz 400 and alpha 3, as the paper's own test says).
        mag = 20 * np.log10(np.abs(L))
        k = int(np.argmax(mag < 0))
        fc_test = math.exp(np.interp(0, [mag[k], mag[k - 1]], [math.log(f[low][k]), math.log(f[low][k - 1])]))
        a = j["analysis"]
        self.assertTrue(a["stable"])
        self.assertAlmostEqual(a["crossover_hz"], fc_test, delta=0.01 * fc_test)
        fc_paper = paper_crossover_hz(c)
        self.assertAlmostEqual(a["crossover_hz"], fc_paper, delta=0.005 * fc_paper)
        pm_test = 180 + np.interp(math.log(fc_test), [math.log(f[low][k - 1]), math.log(f[low][k])],
                                  np.unwrap(np.angle(L))[k - 1:k + 1] * 180 / math.pi)
        pm_test = (pm_test + 180) % 360 - 180
        self.assertAlmostEqual(a["phase_margin_deg"], pm_test, delta=1.0)
        # The step on the design plant: at rest before the dead time has passed, then moving.
        st = j["step"]
        self.assertEqual(len(st["t_s"]), len(st["y"]))
        delay_samples = int(c["delay"] * rate)
        self.assertEqual(st["y"][0], 0.0)
        self.assertGreater(max(st["y"]), 0.5)
        self.assertGreaterEqual(delay_samples, 1)

        # `nanoloop info --json` reads the same topic.
        r = h.client(self.DOMAIN, self.NAME, "info", "x", "--json")
        self.assertEqual(r.returncode, 0, r.stderr)
        cli = json.loads(r.stdout)
        for k2 in ("method", "parameters", "limits", "coefficients", "revision", "plant"):
            self.assertEqual(cli[k2], j[k2], k2)
        r = h.client(self.DOMAIN, self.NAME, "info", "x")
        self.assertEqual(r.returncode, 0, r.stderr)
        self.assertIn("fc-hz", r.stdout)
        self.assertIn("400 Hz", r.stdout)
        r = h.client(self.DOMAIN, self.NAME, "info", "nope")
        self.assertEqual(r.returncode, 2, r.stderr)
        self.assertIn("'nope' is not an axis", r.stderr)
        self.assertIn("allowed: x, y", r.stderr)
        code, e = self.gw.get(self.api("axes", "nope", "controller"))
        self.assertEqual(code, 404, e)
        self.assertIn("'nope'", e["error"])


class ControllerTune(Setup):
    DOMAIN = 189
    NAME = "gw-tune"

    def test(self):
        x0 = self.controller("x")
        y0 = self.controller("y")
        fc0 = next(p["value"] for p in x0["parameters"] if p["key"] == "fc-hz")
        self.assertEqual(fc0, axis_config(self.cfg, "x")["controller"]["fc-hz"])
        # A tune: the endpoint shows the new parameter, new coefficients and the crossover the
        # design targets for it.
        code, r = self.gw.post(self.api("axes", "x", "tune"), {"args": "fc-hz=300"})
        self.assertEqual(code, 200, r)
        x1 = self.controller("x", x0["revision"] + 1)
        self.assertEqual(x1["revision"], x0["revision"] + 1)
        fc1 = next(p["value"] for p in x1["parameters"] if p["key"] == "fc-hz")
        self.assertEqual(fc1, 300.0)
        self.assertNotEqual(x1["coefficients"], x0["coefficients"])
        c1 = dict(axis_config(self.cfg, "x")["controller"], **{"fc-hz": 300.0})
        fc_paper = paper_crossover_hz(c1)
        self.assertAlmostEqual(x1["analysis"]["crossover_hz"], fc_paper, delta=0.005 * fc_paper)
        self.assertLess(fc_paper, paper_crossover_hz(axis_config(self.cfg, "x")["controller"]))
        np.testing.assert_allclose(
            x1["bode"]["controller_mag_db"],
            20 * np.log10(np.abs(controller_response(x1["coefficients"], x1["bode"]["f_hz"]))),
            atol=1e-6)
        # set-limits: the narrowed limits, the controller as it was.
        code, r = self.gw.post(self.api("axes", "x", "limits"), {"args": "reference=-0.01,0.01 slew=50"})
        self.assertEqual(code, 200, r)
        x2 = self.controller("x", x1["revision"] + 1)
        self.assertEqual([x2["limits"]["reference_min"], x2["limits"]["reference_max"]], [-0.01, 0.01])
        self.assertEqual(x2["limits"]["slew_per_s"], 50.0)
        self.assertEqual(x2["coefficients"], x1["coefficients"])
        # A refused tune changes nothing.
        code, r = self.gw.post(self.api("axes", "x", "tune"), {"args": "fc-hz=-5"})
        self.assertEqual(code, 409, r)
        time.sleep(0.2)
        self.assertEqual(self.controller("x")["revision"], x2["revision"])
        # The other axis is untouched.
        y1 = self.controller("y")
        self.assertEqual(y1["revision"], y0["revision"])
        self.assertEqual(y1["coefficients"], y0["coefficients"])


class RecordH5(Setup):
    DOMAIN = 190
    NAME = "gw-rec"

    def setUp(self):
        # The gateway's private directory goes under this TMPDIR: the test sees it emptied.
        self.tmpdir = os.path.join(h.TMP, "serve-tmp")
        os.makedirs(self.tmpdir, exist_ok=True)
        os.environ["TMPDIR"] = self.tmpdir
        try:
            super().setUp()
        finally:
            os.environ.pop("TMPDIR")

    def test(self):
        rate = float(self.cfg["loop"]["rate-hz"])
        seconds, decimate = 0.2, 10
        code, r = self.gw.post(self.api("record"), {"seconds": seconds, "decimate": decimate})
        self.assertEqual(code, 202, r)
        self.assertEqual(r["samples"], round(seconds * rate / decimate))
        until = time.monotonic() + 10
        while True:
            req = urllib.request.Request(self.gw.url + r["url"])
            with urllib.request.urlopen(req, timeout=10) as resp:
                body = resp.read()
                if resp.status == 200:
                    self.assertEqual(resp.headers["Content-Type"], "application/x-hdf5")
                    self.assertIn("attachment", resp.headers["Content-Disposition"])
                    break
            self.assertLess(time.monotonic(), until, "the recording did not finish")
            time.sleep(0.1)
        path = os.path.join(h.TMP, "page.h5")
        with open(path, "wb") as f:
            f.write(body)
        # Downloaded: gone from the gateway and from its directory.
        code, e = self.gw.get(r["url"])
        self.assertEqual(code, 404, e)
        dirs = os.listdir(self.tmpdir)
        self.assertEqual(len(dirs), 1, dirs)
        self.assertEqual(os.listdir(os.path.join(self.tmpdir, dirs[0])), [])
        code, info = self.gw.get(self.api("axes", "x", "controller"))
        self.assertEqual(code, 200, info)
        with h5py.File(path, "r") as f:
            self.assertEqual(f.attrs["daemon"], self.NAME)
            self.assertEqual(f.attrs["rate_hz"], rate)
            self.assertEqual(f.attrs["decimate"], decimate)
            self.assertEqual(f.attrs["created_by"], "nanoloop serve")
            seq = f["seq"][:]
            n = len(seq)
            self.assertEqual(f.attrs["samples"], n)
            self.assertTrue(np.all(seq % decimate == 0))
            lost = int(f.attrs["lost_samples"])  # counted before the decimation
            if lost == 0:
                self.assertTrue(np.all(np.diff(seq) == decimate))
                self.assertEqual(n, round(seconds * rate / decimate))
            for axis in ("x", "y"):
                g = f[axis]
                self.assertEqual(g.attrs["sensor_unit"], "rad")
                self.assertEqual(g.attrs["actuator_unit"], "A")
                self.assertEqual(g["measurement"].attrs["unit"], "rad")
                self.assertEqual(g["output"].attrs["unit"], "A")
                t = g["t"][:]
                self.assertEqual(len(t), n)
                if lost == 0:
                    np.testing.assert_allclose(np.diff(t), decimate / rate, rtol=1e-9)
                c = axis_config(self.cfg, axis)["controller"]
                self.assertEqual(g.attrs["controller"], c["method"])
                for key in ("fc-hz", "alpha", "plant-w0", "delay"):
                    self.assertEqual(g.attrs["parameter." + key], float(c[key]), key)
                self.assertEqual(g.attrs["parameter.fc-hz.unit"], "Hz")
                self.assertEqual(g.attrs["controller_dt_s"], 1.0 / rate)
            co = info["coefficients"]
            np.testing.assert_array_equal(f["x"].attrs["controller_A"], np.array(co["A"]))
            np.testing.assert_array_equal(f["x"].attrs["controller_B"], np.array(co["B"]))
            np.testing.assert_array_equal(f["x"].attrs["controller_C"], np.array(co["C"]))
            np.testing.assert_array_equal(f["x"].attrs["controller_D"], np.array(co["D"]))
            self.assertEqual(json.loads(f["x"].attrs["controller_info"])["parameters"],
                             info["parameters"])
        # At exit the directory is removed.
        self.gw.stop()
        self.assertEqual(os.listdir(self.tmpdir), [])


class RecordRefusals(Setup):
    DOMAIN = 191
    NAME = "gw-recno"

    def refused(self, body, status, *words):
        code, r = self.gw.post(self.api("record"), body)
        self.assertEqual(code, status, (body, r))
        for w in words:
            self.assertIn(w, r["error"], (body, r))
        return r

    def test(self):
        self.refused({}, 400, "seconds: missing", "0 < seconds <= 10")
        self.refused({"seconds": 0}, 400, "seconds: 0 is not allowed", "0 < seconds <= 10")
        self.refused({"seconds": 11}, 400, "seconds: 11 is not allowed")
        self.refused({"seconds": "1"}, 400, "seconds")
        self.refused({"seconds": 1, "decimate": 0}, 400, "decimate: 0 is not allowed", "1..1000")
        self.refused({"seconds": 1, "decimate": 1.5}, 400, "decimate: 1.5 is not allowed")
        self.refused({"seconds": 1, "decimate": 1001}, 400, "decimate: 1001")
        self.refused({"seconds": 1, "every": 2}, 400, "every")
        code, r = self.gw.post("/api/setups/nope/record", {"seconds": 1})
        self.assertEqual(code, 404, r)
        self.assertIn("'nope'", r["error"])
        # One recording per daemon at a time.
        code, r = self.gw.post(self.api("record"), {"seconds": 2, "decimate": 100})
        self.assertEqual(code, 202, r)
        second = self.refused({"seconds": 1}, 409, "one recording per daemon at a time", r["id"])
        self.assertNotIn("id", second)
        code, e = self.gw.get(self.api("record", "0-deadbeef"))
        self.assertEqual(code, 404, e)
        self.assertIn("no recording '0-deadbeef'", e["error"])
        code, e = self.gw.request("DELETE", self.api("record"))
        self.assertEqual(code, 405, e)


if __name__ == "__main__":
    unittest.main(argv=sys.argv[:1] + sys.argv[1:], verbosity=2)
