#!/usr/bin/env python3
"""`nanoloop serve` against nanoloopd on the simulated FSM (config/fsm-pid-alpha.yaml, 50 kHz,
axes x and y), over loopback. ctest runs one test per process:
    test_gateway.py TestName
Domain ids: 170-177, 193, 222 and 223 (one per test, so a daemon left over by one cannot answer another).
Tests that need python3-websocket exit 77 (skipped) with the reason when it is missing."""

import json
import os
import socket
import base64
import struct
import subprocess
import sys
import threading
import time
import unittest

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import gateway_harness as h  # noqa: E402

try:
    import websocket  # python3-websocket
except ImportError:
    websocket = None

FSM = "fsm-pid-alpha.yaml"
RATE_HZ = 50000.0  # config/fsm-pid-alpha.yaml loop.rate-hz
HEADER = struct.Struct("<IHHIIQQ")
RECORD_BYTES_2_AXES = 24 + 2 * 48


def need_websocket():
    if websocket is None:
        print("SKIP: python3-websocket is not installed (apt-get install python3-websocket)")
        sys.exit(77)


class Setup(unittest.TestCase):
    """A daemon (or several) and a gateway on one domain, for one test."""
    DOMAIN = 0
    DAEMONS = (("gw-fsm", FSM),)
    SERVE_ARGS = ()

    def setUp(self):
        self.daemons = [h.Daemon(h.config_copy(cfg, name), self.DOMAIN, name) for name, cfg in self.DAEMONS]
        for d in self.daemons:
            self.assertTrue(d.ready(), d.text_log())
        self.d = self.daemons[0]
        self.gw = h.Serve(self.DOMAIN, *self.SERVE_ARGS)
        self.assertIsNotNone(self.gw.url, "serve printed: " + self.gw.first_line)
        self.gw.wait_setups([d.name for d in self.daemons])

    def tearDown(self):
        out, err = self.gw.stop()
        for d in self.daemons:
            d.stop()
        print("serve stdout:", out, "\nserve stderr:", err)  # shown by ctest on failure

    def api(self, *parts):
        return "/api/setups/" + "/".join(parts)


class SetupsAndStatus(Setup):
    DOMAIN = 170
    DAEMONS = (("gw-a", FSM), ("gw-b", "piezo-pi2d.yaml"))

    def test(self):
        # Two daemons on one domain: two setups, each with its config's rate and axes.
        code, j = self.gw.get("/api/setups")
        self.assertEqual(code, 200, j)
        by = {s["daemon"]: s for s in j["setups"]}
        self.assertEqual(set(by), {"gw-a", "gw-b"})
        self.assertEqual(by["gw-a"]["rate_hz"], RATE_HZ)
        self.assertEqual(by["gw-b"]["rate_hz"], 30000.0)  # config/piezo-pi2d.yaml loop.rate-hz
        self.assertEqual(by["gw-a"]["axes"], ["x", "y"])
        # The status is `nanoloop status --json`'s, under the API's names.
        code, s = self.gw.get(self.api("gw-a", "status"))
        self.assertEqual(code, 200, s)
        cli = self.d.status()
        for k in ("rate_hz", "realtime", "alive"):
            self.assertEqual(s[k], cli[k], k)
        for k in ("cycles", "overruns", "trips", "commands_rejected", "telemetry_dropped"):
            self.assertIn(k, s)
        self.assertLessEqual(s["cycles"], cli["cycles"])  # the gateway's was asked first
        self.assertGreater(s["cycles"], 0)
        for k in ("min_ns", "p50_ns", "p99_ns", "p999_ns", "max_ns"):
            self.assertIn(k, s["wake_latency"])
            self.assertIn(k, s["exec_time"])
        self.assertEqual([a["name"] for a in s["axes"]], [a["name"] for a in cli["axes"]])
        for a, c in zip(s["axes"], cli["axes"]):
            for k in ("state", "fault", "controller", "sensor", "sensor_unit", "actuator", "actuator_unit"):
                self.assertEqual(a[k], c[k], k)
        self.assertEqual(s["axes"][0]["sensor_unit"], "rad")  # fsm.x.angle
        self.assertEqual(s["axes"][0]["actuator_unit"], "A")  # fsm.x.current
        self.assertEqual(s["axes"][0]["controller"], "pid-alpha")
        code, c = self.gw.get(self.api("gw-a", "axes", "x", "controller"))
        self.assertEqual(code, 200, c)
        self.assertEqual(c["method"], "pid-alpha")
        if websocket is None:
            print("SKIP (rest of the test): python3-websocket is not installed")
            return
        # /ws/status: both daemons' Status as it comes, and a killed daemon reported lost.
        ws = websocket.create_connection(f"ws://{self.gw.host}:{self.gw.port}/ws/status", timeout=5)
        seen = set()
        until = time.monotonic() + 3
        while seen != {"gw-a", "gw-b"} and time.monotonic() < until:
            f = json.loads(ws.recv())
            if f["type"] == "status":
                seen.add(f["daemon"])
                self.assertIn("wake_latency", f)
        self.assertEqual(seen, {"gw-a", "gw-b"})
        self.daemons[1].p.kill()
        lost = None
        until = time.monotonic() + 3  # the Status deadline is 500 ms (dds::kStatusDeadline)
        while lost is None and time.monotonic() < until:
            f = json.loads(ws.recv())
            if f["type"] == "lost":
                lost = f["daemon"]
        ws.close()
        self.assertEqual(lost, "gw-b")
        code, j = self.gw.get("/api/setups")
        self.assertEqual({s["daemon"]: s["alive"] for s in j["setups"]}, {"gw-a": True, "gw-b": False})


class StepThroughRest(Setup):
    DOMAIN = 171

    def test(self):
        # The step of tests/integration/dds's FsmStepOverDds... through REST: the same config,
        # the same comparison with `nanoloop simulate` and the same tolerances as `nanoloop move`
        # has there, so REST and the CLI measure the same step.
        code, arm = self.gw.post(self.api(self.d.name, "axes", "x", "arm"))
        self.assertEqual(code, 200, arm)
        self.assertEqual(arm["code"], 0)
        code, mv = self.gw.post(self.api(self.d.name, "axes", "x", "move"),
                                {"spec": "step:amplitude=1e-4", "seconds": 0.1})
        self.assertEqual(code, 200, mv)
        self.assertEqual(mv["reply"]["code"], 0)
        m = mv["metrics"]
        sim = h.run([h.CLIENT_BIN, "simulate", "--config", self.d.config, "--trajectory",
                     "step:amplitude=1e-4", "--duration", "0.1", "--json"])
        self.assertEqual(sim.returncode, 0, sim.stderr)
        s = json.loads(sim.stdout)
        mx, sx = m["axes"]["x"], s["axes"]["x"]
        print(f"[ measured ] overshoot_pct rest / simulate: {mx['overshoot_pct']} / {sx['overshoot_pct']}; "
              f"settling_time_ms {mx['settling_time_ms']} / {sx['settling_time_ms']}")
        # 5000 samples = 0.1 s at 50 kHz; the tolerances are tests/integration/dds's: 0.2 point
        # (the 16-bit sensor's quantum is 0.3 % of the step), one sample in settling time.
        self.assertEqual(m["samples"], 5000)
        self.assertEqual(m["lost_samples"], 0)
        self.assertAlmostEqual(mx["overshoot_pct"], sx["overshoot_pct"], delta=0.2)
        self.assertAlmostEqual(mx["settling_time_ms"], sx["settling_time_ms"], delta=0.02)
        self.assertAlmostEqual(mx["rms_error"], sx["rms_error"], delta=0.02 * sx["rms_error"])
        # The same metrics as `nanoloop move --json` (which are simulate's, the same code).
        for k in ("overshoot_pct", "settling_time_ms", "rms_error", "max_error", "final_error"):
            self.assertIn(k, mx)
        for k in ("daemon", "samples", "lost_samples", "sample_period_s", "duration_s", "rate_hz"):
            self.assertIn(k, m)


class Refusals(Setup):
    DOMAIN = 172

    def test(self):
        # The daemon's own message for a set-point outside the reference limits (+-0.0262 rad),
        # as the CLI gets it: `nanoloop setpoint` first (it releases the lease at exit).
        r = h.client(self.DOMAIN, self.d.name, "setpoint", "x", "1.0")
        self.assertEqual(r.returncode, 1, r.stderr)
        code, j = self.gw.post(self.api(self.d.name, "axes", "x", "setpoint"), {"value": 1.0})
        self.assertEqual(code, 409, j)
        self.assertNotEqual(j["code"], 0)
        self.assertTrue(j["message"])
        self.assertIn(j["message"], r.stderr)
        self.assertIn(j["message"], j["error"])

        def err(code_want, method, path, body=None, raw=None, *words):
            code, j = self.gw.request(method, path, body=body, raw=raw)
            self.assertEqual(code, code_want, (path, j))
            for w in words:
                self.assertIn(w, j["error"], (path, j))
            return j

        sp = self.api(self.d.name, "axes", "x", "setpoint")
        err(400, "POST", sp, None, b"{not json", "body", "not JSON")
        err(400, "POST", sp, None, b"[1,2]", "body", "array", "object")
        err(400, "POST", sp, {"value": "high"}, None, "value", "high", "number")
        err(400, "POST", sp, {"valeu": 1e-5}, None, "valeu", "allowed: value, velocity")
        err(400, "POST", sp, None, b'{"value":' + b"[" * 20 + b"]" * 20 + b"}", "nested")
        err(404, "POST", self.api(self.d.name, "axes", "q", "arm"), {}, None, "axis", "'q'", "x, y")
        err(404, "POST", self.api("nobody", "axes", "x", "arm"), {}, None, "daemon", "'nobody'", self.d.name)
        err(404, "POST", self.api(self.d.name, "axes", "x", "fly"), {}, None, "fly", "allowed")
        err(405, "GET", self.api(self.d.name, "axes", "x", "arm"), None, None, "GET", "POST")
        err(404, "GET", "/api/nothing", None, None)
        err(404, "GET", "/static/..%2Fsecret", None, None, "not a file name")
        err(400, "POST", self.api(self.d.name, "axes", "x", "move"), {}, None, "spec", "missing")
        # A body over 128 KiB: refused from its Content-Length, before it is read.
        c = self.gw.connection()
        c.putrequest("POST", sp)
        c.putheader("Content-Type", "application/json")
        c.putheader("Content-Length", str(200 * 1024))
        c.endheaders()
        res = c.getresponse()
        self.assertEqual(res.status, 413)
        self.assertIn("body", json.loads(res.read())["error"])
        # A refused move: the daemon's parser's message.
        code, j = self.gw.post(self.api(self.d.name, "axes", "x", "move"), {"spec": "zigzag:amplitude=1"})
        self.assertEqual(code, 409, j)
        self.assertIn("zigzag", j["reply"]["message"])


class Token(unittest.TestCase):
    DOMAIN = 173

    def test(self):
        # Not loopback and no token: refused, exit 64, saying why.
        r = h.run([h.CLIENT_BIN, "serve", "--listen", "0.0.0.0:0", "--domain", str(self.DOMAIN)], timeout=10)
        self.assertEqual(r.returncode, 64, r.stdout + r.stderr)
        self.assertIn("0.0.0.0:0", r.stderr)
        self.assertIn("token is required", r.stderr)
        # A token readable by others is refused too.
        path = os.path.join(h.TMP, "token")
        with open(path, "w") as f:
            f.write("s3cret-token-0123456789\n")
        os.chmod(path, 0o644)
        r = h.run([h.CLIENT_BIN, "serve", "--token-file", path, "--domain", str(self.DOMAIN)], timeout=10)
        self.assertEqual(r.returncode, 64, r.stderr)
        self.assertIn("chmod 600", r.stderr)
        os.chmod(path, 0o600)
        # With a token: every /api request carries it.
        gw = h.Serve(self.DOMAIN, "--token-file", path)
        try:
            self.assertIn("needs the token", gw.first_line)
            code, j = gw.get("/api/setups")
            self.assertEqual(code, 401, j)
            self.assertIn("token", j["error"])
            code, _ = gw.get("/api/setups", headers={"Authorization": "Bearer wrong-token-0123456789"})
            self.assertEqual(code, 401)
            code, _ = gw.get("/api/setups", headers={"Authorization": "Bearer s3cret-token-0123456789"})
            self.assertEqual(code, 200)
            code, _ = gw.get("/api/setups?token=s3cret-token-0123456789")
            self.assertEqual(code, 200)
        finally:
            gw.stop()
        # Loopback without a token says so. And at most 64 connections: the 65th is told so.
        gw = h.Serve(self.DOMAIN)
        held = []
        try:
            self.assertIn("no token required", gw.first_line)
            for _ in range(64):
                held.append(socket.create_connection((gw.host, gw.port)))
            time.sleep(0.3)  # accepted
            extra = socket.create_connection((gw.host, gw.port))
            extra.settimeout(5)
            answer = extra.recv(4096).decode()
            extra.close()
            self.assertIn(" 503 ", answer)
            self.assertIn("connections: 64 open; allowed: at most 64", answer)
            for c in held:
                c.close()
            held = []
            time.sleep(0.3)
            code, _ = gw.get("/api/setups")
            self.assertEqual(code, 200)
        finally:
            for c in held:
                c.close()
            gw.stop()


def frames(ws, seconds):
    """Binary frames received for `seconds`: (header tuple, records bytes)."""
    out = []
    until = time.monotonic() + seconds
    while time.monotonic() < until:
        data = ws.recv()
        if isinstance(data, bytes):
            out.append((HEADER.unpack_from(data, 0), data[HEADER.size:]))
    return out


class TelemetryFrames(Setup):
    DOMAIN = 174

    def test(self):
        need_websocket()
        base = f"ws://{self.gw.host}:{self.gw.port}/ws/telemetry?daemon={self.d.name}"
        # Default decimation: at most 2000 samples/s reach the browser: 50 kHz / 25.
        ws = websocket.create_connection(base, timeout=5)
        hello = json.loads(ws.recv())
        ws.close()
        self.assertEqual(hello["decimate"], 25)
        ws = websocket.create_connection(base + "&decimate=10", timeout=5)
        hello = json.loads(ws.recv())
        self.assertEqual(hello["type"], "hello")
        self.assertEqual(hello["axes"], ["x", "y"])
        self.assertEqual(hello["rate_hz"], RATE_HZ)
        self.assertEqual(hello["decimate"], 10)
        self.assertEqual(hello["units"]["x"], {"sensor_unit": "rad", "actuator_unit": "A"})
        got = frames(ws, 0.5)
        ws.close()
        seqs, ts = [], []
        for (magic, version, n_axes, n, dec, dropped, lost), body in got:
            self.assertEqual((magic, version, n_axes, dec), (0x4E4C5446, 1, 2, 10))
            self.assertEqual(len(body), n * RECORD_BYTES_2_AXES)
            for k in range(n):
                seq, t, _due = struct.unpack_from("<QdQ", body, k * RECORD_BYTES_2_AXES)
                seqs.append(seq)
                ts.append(t)
        # 0.5 s at 50 kHz / 10: about 2500 samples, every 10th seq, 10 periods apart in loop time.
        self.assertGreater(len(seqs), 1000)
        self.assertEqual({b - a for a, b in zip(seqs, seqs[1:])}, {10})
        self.assertTrue(all(s % 10 == 0 for s in seqs))
        self.assertAlmostEqual(ts[1] - ts[0], 10 / RATE_HZ, delta=1e-9)
        # A bad decimation is refused before the upgrade, naming it.
        c = self.gw.connection()
        c.request("GET", f"/ws/telemetry?daemon={self.d.name}&decimate=0",
                  headers={"Connection": "Upgrade", "Upgrade": "websocket", "Sec-WebSocket-Version": "13",
                           "Sec-WebSocket-Key": base64.b64encode(os.urandom(16)).decode()})
        res = c.getresponse()
        self.assertEqual(res.status, 400)
        self.assertIn("decimate: '0'", json.loads(res.read())["error"])


class DecimatedViewers(Setup):
    """A default viewer with envelopes next to a full-rate one (domain 193)."""
    DOMAIN = 193

    def test(self):
        need_websocket()
        # x armed and running a 50 Hz triangle: its reference changes every cycle, so the
        # envelope of 25 cycles is wider than any one of them.
        r = h.client(self.DOMAIN, self.d.name, "arm", "all")
        self.assertEqual(r.returncode, 0, r.stderr)
        mover = subprocess.Popen([h.CLIENT_BIN, "move", "x", "triangle:amplitude=1e-4,freq=50", "--for", "3",
                                  "--domain", str(self.DOMAIN), "--daemon", self.d.name],
                                 stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        self.addCleanup(h.stop, mover)
        time.sleep(0.5)
        base = f"ws://{self.gw.host}:{self.gw.port}/ws/telemetry?daemon={self.d.name}"
        full = websocket.create_connection(base + "&decimate=1", timeout=5)
        json.loads(full.recv())
        ws = websocket.create_connection(base + "&envelope=1", timeout=5)
        hello = json.loads(ws.recv())
        self.assertEqual(hello["decimate"], 25)  # the daemon's D: 50 kHz / 2000 per s
        self.assertEqual(hello["frame_version"], 2)
        got_full = []
        reader = threading.Thread(target=lambda: got_full.extend(frames(full, 0.5)))
        reader.start()
        got = frames(ws, 0.5)
        reader.join()
        ws.close()
        full.close()
        rec = 24 + 2 * (48 + 64)
        seqs, wide = [], 0
        for (magic, version, n_axes, n, dec, dropped, lost), body in got:
            self.assertEqual((magic, version, n_axes, dec), (0x4E4C5446, 2, 2, 25))
            self.assertEqual(len(body), n * rec)
            for k in range(n):
                off = k * rec
                seqs.append(struct.unpack_from("<Q", body, off)[0])
                for a in range(2):
                    v = struct.unpack_from("<dddd", body, off + 24 + a * 48)
                    lo = struct.unpack_from("<dddd", body, off + 24 + 2 * 48 + a * 64)
                    hi = struct.unpack_from("<dddd", body, off + 24 + 2 * 48 + a * 64 + 32)
                    for c in range(4):  # each value lies in the envelope of what it stands for
                        self.assertLessEqual(lo[c], v[c])
                        self.assertLessEqual(v[c], hi[c])
                    wide += lo[0] < hi[0]  # the reference moved within the 25 samples
        # 0.5 s at 2000 per s: about 1000, every 25th seq, none skipped.
        self.assertGreater(len(seqs), 400)
        self.assertTrue(all(s % 25 == 0 for s in seqs))
        self.assertEqual({b - a for a, b in zip(seqs, seqs[1:])}, {25})
        self.assertGreater(wide, len(seqs) // 2)  # x's envelopes are wider than their sample
        # The full-rate viewer alongside got every sample (version 1 frames).
        fseq = []
        for hd, body in got_full:
            self.assertEqual(hd[1], 1)
            fseq += [struct.unpack_from("<Q", body, k * RECORD_BYTES_2_AXES)[0] for k in range(hd[3])]
        self.assertGreater(len(fseq), 2000)
        self.assertEqual({b - a for a, b in zip(fseq, fseq[1:])}, {1})


def raw_ws(host, port, path):
    """A WebSocket opened by hand with a small receive buffer, that then reads nothing."""
    s = socket.socket()
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    s.connect((host, port))
    key = base64.b64encode(os.urandom(16)).decode()
    s.sendall((f"GET {path} HTTP/1.1\r\nHost: {host}:{port}\r\nUpgrade: websocket\r\n"
               f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n\r\n").encode())
    head = b""
    while b"\r\n\r\n" not in head:
        head += s.recv(1)
    assert b" 101 " in head, head
    return s


def read_ws_frame(s):
    def exact(n):
        b = b""
        while len(b) < n:
            chunk = s.recv(n - len(b))
            if not chunk:
                raise EOFError
            b += chunk
        return b
    opcode, payload = None, b""
    while True:  # a message's frames: the first has the opcode, the last the FIN bit
        b0, b1 = exact(2)
        n = b1 & 0x7F
        if n == 126:
            n = struct.unpack(">H", exact(2))[0]
        elif n == 127:
            n = struct.unpack(">Q", exact(8))[0]
        if opcode is None:
            opcode = b0 & 0x0F
        payload += exact(n)
        if b0 & 0x80:
            return opcode, payload


class StalledViewer(Setup):
    DOMAIN = 175

    def test(self):
        need_websocket()
        before = self.d.status()["telemetry_dropped"]
        # A full-rate viewer that never reads (6 MB/s it does not take), and one that reads.
        stalled = raw_ws(self.gw.host, self.gw.port, f"/ws/telemetry?daemon={self.d.name}&decimate=1")
        ws = websocket.create_connection(
            f"ws://{self.gw.host}:{self.gw.port}/ws/telemetry?daemon={self.d.name}&decimate=10", timeout=5)
        json.loads(ws.recv())
        got = frames(ws, 1.5)
        ws.close()
        # The reader got its samples all along (1.5 s at 50 kHz / 10: 7500), without a gap; at
        # least a third of them arrived within the window on a loaded machine.
        seqs = []
        for hd, body in got:
            seqs += [struct.unpack_from("<Q", body, k * RECORD_BYTES_2_AXES)[0] for k in range(hd[3])]
        self.assertGreater(len(seqs), 2500)
        self.assertEqual({b - a for a, b in zip(seqs, seqs[1:])}, {10})
        # The daemon lost nothing for it.
        self.assertEqual(self.d.status()["telemetry_dropped"], before)
        # The stalled viewer's own queue dropped its oldest frames, and its frames say so: 3 s
        # of full rate are 150 frames of 1000 samples (120 kB), more than its queue (64) and the
        # kernel's socket buffers (a few MB on loopback) hold.
        time.sleep(1.5)
        stalled.settimeout(5)
        dropped = 0
        for _ in range(400):
            op, data = read_ws_frame(stalled)
            if op == 2:
                dropped = HEADER.unpack_from(data, 0)[5]
                if dropped > 0:
                    break
        stalled.close()
        self.assertGreater(dropped, 0)


class PythonModule(Setup):
    DOMAIN = 176

    def test(self):
        need_websocket()
        sys.path.insert(0, os.environ.get("NANOLOOP_GATEWAY_PYTHON", "daemon/gateway/python"))
        import nanoloop_gateway as nl
        g = nl.connect(self.gw.url)
        self.assertEqual([s["daemon"] for s in g.setups()], [self.d.name])
        d = g.daemon()
        self.assertEqual([a["name"] for a in d.status()["axes"]], ["x", "y"])
        self.assertEqual(g.status(self.d.name)["daemon"], self.d.name)
        self.assertEqual(g.status()["daemon"], self.d.name)  # the only one
        self.assertEqual(d.arm("x")["code"], 0)
        self.assertEqual(d.status()["axes"][0]["state"], "RUNNING")  # arm answers once it shows
        m = d.move("x", "step:amplitude=1e-4", seconds=0.05)
        self.assertIn("overshoot_pct", m["axes"]["x"])
        self.assertEqual(m["samples"], 2500)  # a step's window is its settle time: 0.05 s at 50 kHz
        with self.assertRaises(nl.Refused) as e:
            d.setpoint("x", 1.0)
        self.assertTrue(e.exception.reply["message"])
        r = d.record(0.2, decimate=10)
        # 0.2 s of loop time at 50 kHz / 10: 1000 samples, 10 periods apart.
        self.assertEqual(len(r["t"]), 1000)
        self.assertEqual(r["lost"], 0)
        for name in ("x", "y"):
            for k in ("t", "reference", "measurement", "error", "output", "state"):
                self.assertEqual(len(r["axes"][name][k]), 1000, (name, k))
        self.assertAlmostEqual(float(r["t"][1] - r["t"][0]), 10 / RATE_HZ, delta=1e-9)
        self.assertTrue((r["axes"]["x"]["state"] == 2).all())  # RUNNING
        self.assertAlmostEqual(float(r["axes"]["x"]["reference"][-1]), 1e-4, delta=1e-12)


class FrameRate(Setup):
    """At most one frame per viewer per 20 ms, every sample in them (domain 222)."""
    DOMAIN = 222
    PERIOD_S = 0.020  # the gateway's frame period (gateway.cpp TelemetryHub::kFramePeriod)

    def test(self):
        need_websocket()
        base = f"ws://{self.gw.host}:{self.gw.port}/ws/telemetry?daemon={self.d.name}"
        # A default viewer (the decimated topic: a DDS message every ~4 ms) and a full-rate one
        # (the full-rate topic: every ~10 ms); both read for 2 s after 0.5 s of start.
        got = {}

        def read(name, query):
            ws = websocket.create_connection(base + query, timeout=5)
            json.loads(ws.recv())
            frames(ws, 0.5)
            out = []
            until = time.monotonic() + 2.0
            while time.monotonic() < until:
                data = ws.recv()
                if isinstance(data, bytes):
                    out.append((time.monotonic(), HEADER.unpack_from(data, 0), data[HEADER.size:]))
            ws.close()
            got[name] = out

        readers = [threading.Thread(target=read, args=("decimated", "")),
                   threading.Thread(target=read, args=("full", "&decimate=1"))]
        for r in readers:
            r.start()
        for r in readers:
            r.join()
        for name, step, rec in (("decimated", 25, RECORD_BYTES_2_AXES), ("full", 1, RECORD_BYTES_2_AXES)):
            fs = got[name]
            self.assertGreater(len(fs), 10, name)
            seqs, ts = [], []
            for _, hd, body in fs:
                self.assertEqual(len(body), hd[3] * rec)
                seqs += [struct.unpack_from("<Q", body, k * rec)[0] for k in range(hd[3])]
                ts += [struct.unpack_from("<d", body, k * rec + 8)[0] for k in range(hd[3])]
            # One frame per period at most: span / 20 ms + 1, the span being the longer of the
            # time they took to arrive and the loop time their samples cover (a stall of this
            # process or of the gateway shortens only one of them); 10 more for a stall at an
            # end. A frame per DDS message would be ~250 a second (the decimated topic).
            span = max(fs[-1][0] - fs[0][0], ts[-1] - ts[0])
            self.assertLessEqual(len(fs), span / self.PERIOD_S + 1 + 10, (name, len(fs), span))
            # Every sample of the daemon is in them, none skipped: 2000/s and 50 000/s for 2 s,
            # at least a third of them within the window on a loaded machine.
            self.assertEqual({b - a for a, b in zip(seqs, seqs[1:])}, {step}, name)
            self.assertGreater(len(seqs), 2.0 * RATE_HZ / step / 3, name)


class KeepOffCpu(Setup):
    """serve --keep-off-cpu: no thread of the gateway on that CPU (domain 223)."""
    DOMAIN = 223
    CPU = max(os.sched_getaffinity(0))
    SERVE_ARGS = ("--keep-off-cpu", str(CPU))

    def test(self):
        need_websocket()
        allowed = os.sched_getaffinity(0)
        if len(allowed) < 2:
            print("SKIP: one CPU only: nothing to keep off")
            sys.exit(77)
        # A viewer, so that the hub's thread and its DDS reader exist too.
        ws = websocket.create_connection(
            f"ws://{self.gw.host}:{self.gw.port}/ws/telemetry?daemon={self.d.name}", timeout=5)
        json.loads(ws.recv())
        self.assertTrue(frames(ws, 0.3))
        tids = os.listdir(f"/proc/{self.gw.p.pid}/task")
        self.assertGreater(len(tids), 3)  # main, Asio's second, the status follower, Cyclone's, the hub
        for t in tids:
            self.assertEqual(os.sched_getaffinity(int(t)), allowed - {self.CPU}, t)
        ws.close()
        # A CPU this process may not use is refused, naming the option, the value and the allowed.
        bad = max(allowed) + 1
        r = h.run([h.CLIENT_BIN, "serve", "--keep-off-cpu", str(bad), "--domain", str(self.DOMAIN)], timeout=10)
        self.assertEqual(r.returncode, 2, r.stdout + r.stderr)
        self.assertIn(f"--keep-off-cpu {bad}: not allowed", r.stderr)
        self.assertIn("allowed: " + ", ".join(str(c) for c in sorted(allowed)), r.stderr)


if __name__ == "__main__":
    unittest.main(argv=sys.argv[:1] + sys.argv[1:], verbosity=2)
