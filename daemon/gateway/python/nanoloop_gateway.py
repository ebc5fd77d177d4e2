"""nanoloop from Python, over `nanoloop serve` (README "Dashboard and HTTP API").

Standard library plus Debian's python3-websocket (record) and python3-numpy (record's arrays):

    import nanoloop_gateway as nl
    g = nl.connect("http://127.0.0.1:8080")          # token=... when the gateway needs one
    print(g.setups())
    d = g.daemon("fsm-sim")                            # or g.daemon() for the only one
    d.arm("x")
    m = d.move("x", "step:amplitude=1e-4")              # the metrics of `nanoloop move --json`
    r = d.record(0.5)                                   # numpy arrays per axis, and the loss

Every command is answered by the daemon (it is the one judge): a refusal raises Refused with the
daemon's message; other errors of the gateway raise GatewayError with its message.
"""

import json
import struct
import urllib.error
import urllib.parse
import urllib.request

FRAME_MAGIC = 0x4E4C5446
_HEADER = struct.Struct("<IHHIIQQ")  # 32 bytes
_RECORD_HEAD = struct.Struct("<QdQ")  # seq, t, due_ns
_AXIS = struct.Struct("<dddddBB6x")  # reference, measurement, error, output, excitation, state, active


class GatewayError(Exception):
    """An HTTP error of the gateway: .status and the message it gave (naming field and value)."""

    def __init__(self, status, message, body=None):
        super().__init__(f"HTTP {status}: {message}")
        self.status = status
        self.message = message
        self.body = body


class Refused(GatewayError):
    """The daemon refused the command (HTTP 409); .reply is its Reply."""

    def __init__(self, status, message, body):
        super().__init__(status, message, body)
        self.reply = body.get("reply", body)


def decode_frame(data):
    """A binary /ws/telemetry frame as (header dict, list of (seq, t, due_ns, [axis tuples]))."""
    magic, version, n_axes, n, decimate, dropped, lost = _HEADER.unpack_from(data, 0)
    if magic != FRAME_MAGIC or version != 1:
        raise ValueError(f"not a nanoloop telemetry frame (magic {magic:#x}, version {version})")
    header = dict(n_axes=n_axes, n_samples=n, decimate=decimate, frames_dropped=dropped, samples_lost=lost)
    off = _HEADER.size
    records = []
    for _ in range(n):
        seq, t, due = _RECORD_HEAD.unpack_from(data, off)
        off += _RECORD_HEAD.size
        axes = []
        for _ in range(n_axes):
            axes.append(_AXIS.unpack_from(data, off))
            off += _AXIS.size
        records.append((seq, t, due, axes))
    if off != len(data):
        raise ValueError(f"frame of {len(data)} bytes, {off} expected for {n} samples of {n_axes} axes")
    return header, records


class Gateway:
    def __init__(self, url, token=None, timeout=30.0):
        self.url = url.rstrip("/")
        self.token = token
        self.timeout = timeout

    def _request(self, method, path, body=None, timeout=None):
        data = None if body is None else json.dumps(body).encode()
        req = urllib.request.Request(self.url + path, data=data, method=method)
        req.add_header("Content-Type", "application/json")
        if self.token:
            req.add_header("Authorization", "Bearer " + self.token)
        try:
            with urllib.request.urlopen(req, timeout=timeout or self.timeout) as r:
                return json.loads(r.read() or b"{}")
        except urllib.error.HTTPError as e:
            raw = e.read()
            try:
                j = json.loads(raw)
            except ValueError:
                j = {"error": raw.decode(errors="replace")}
            msg = j.get("error") or j.get("message") or str(e)
            if e.code == 409:
                raise Refused(e.code, msg, j) from None
            raise GatewayError(e.code, msg, j) from None

    def setups(self):
        """The daemons on the gateway's domain: [{"daemon", "rate_hz", "realtime", "alive", "axes"}]."""
        return self._request("GET", "/api/setups")["setups"]

    def daemon(self, name=None):
        """A handle on one daemon (name None: the only one the gateway sees)."""
        if name is None:
            names = [s["daemon"] for s in self.setups()]
            if len(names) != 1:
                raise GatewayError(400, f"daemon: give a name; the gateway sees {names or 'none'}")
            name = names[0]
        return Daemon(self, name)

    # Shortcuts: g.status(), g.arm("x"), g.move("x", spec), g.record(0.2), ... on the daemon
    # given by daemon= or, without it, on the only one the gateway sees.
    def status(self, daemon=None):
        return self.daemon(daemon).status()

    def arm(self, axis="all", daemon=None):
        return self.daemon(daemon).arm(axis)

    def disarm(self, axis="all", daemon=None):
        return self.daemon(daemon).disarm(axis)

    def reset(self, axis="all", daemon=None):
        return self.daemon(daemon).reset(axis)

    def stop(self, axis="all", daemon=None):
        return self.daemon(daemon).stop(axis)

    def setpoint(self, axis, value, velocity=None, daemon=None):
        return self.daemon(daemon).setpoint(axis, value, velocity)

    def move(self, axis, spec, seconds=None, daemon=None):
        return self.daemon(daemon).move(axis, spec, seconds)

    def record(self, seconds, decimate=1, daemon=None):
        return self.daemon(daemon).record(seconds, decimate)


class Daemon:
    def __init__(self, gateway, name):
        self.g = gateway
        self.name = name
        self._base = "/api/setups/" + urllib.parse.quote(name, safe="")

    def _axis(self, axis, verb, body=None, timeout=None):
        path = f"{self._base}/axes/{urllib.parse.quote(axis, safe='')}/{verb}"
        return self.g._request("POST", path, body if body is not None else {}, timeout)

    def status(self):
        """The daemon's Status (states, faults, counters, loop timing), as /status answers it."""
        return self.g._request("GET", self._base + "/status")

    def arm(self, axis="all"):
        return self._axis(axis, "arm")

    def disarm(self, axis="all"):
        return self._axis(axis, "disarm")

    def reset(self, axis="all"):
        return self._axis(axis, "reset")

    def stop(self, axis="all"):
        return self._axis(axis, "stop")

    def setpoint(self, axis, value, velocity=None):
        body = {"value": float(value)}
        if velocity is not None:
            body["velocity"] = float(velocity)
        return self._axis(axis, "setpoint", body)

    def tune(self, axis, args, force=False):
        return self._axis(axis, "tune", {"args": args, "force": force})

    def select(self, axis, yaml_text, force=False):
        return self._axis(axis, "select", {"yaml": yaml_text, "force": force})

    def limits(self, axis, args):
        return self._axis(axis, "limits", {"args": args})

    def move(self, axis, spec, seconds=None):
        """Runs the trajectory spec (`nanoloop move`'s grammar) and returns its metrics dict
        (overshoot_pct, settling_time_ms, rms_error, ... under ["axes"][axis])."""
        body = {"spec": spec}
        if seconds is not None:
            body["seconds"] = float(seconds)
        return self._axis(axis, "move", body, timeout=self.g.timeout + (seconds or 0) + 60)["metrics"]

    def record(self, seconds, decimate=1):
        """Telemetry for `seconds` of loop time from /ws/telemetry: {"axes": {name: {"t",
        "reference", "measurement", "error", "output", "state"}}, "seq", "t", "lost", "dropped",
        "rate_hz", "decimate"}; numpy arrays. lost: samples missing from the sequence numbers
        (decimation accounted for); dropped: frames the gateway dropped for this connection."""
        import numpy as np
        import websocket  # python3-websocket

        u = urllib.parse.urlsplit(self.g.url)
        scheme = "wss" if u.scheme == "https" else "ws"
        q = {"daemon": self.name, "decimate": str(int(decimate))}
        if self.g.token:
            q["token"] = self.g.token
        ws = websocket.create_connection(
            f"{scheme}://{u.netloc}/ws/telemetry?{urllib.parse.urlencode(q)}", timeout=self.g.timeout)
        try:
            hello = json.loads(ws.recv())
            names = hello["axes"]
            n_dec = int(hello["decimate"])
            seq, t, rows = [], [], []
            dropped = 0
            while True:
                data = ws.recv()
                if isinstance(data, str):
                    continue
                h, recs = decode_frame(data)
                dropped = h["frames_dropped"]
                for s, ts, _due, axes in recs:
                    if t and ts - t[0] >= seconds - 0.5 * n_dec / hello["rate_hz"]:
                        break
                    seq.append(s)
                    t.append(ts)
                    rows.append(axes)
                else:
                    continue
                break
        finally:
            ws.close()
        seq = np.array(seq, dtype=np.uint64)
        t = np.array(t)
        out = {}
        for i, name in enumerate(names):
            a = np.array([r[i] for r in rows]) if rows else np.zeros((0, 7))
            out[name] = {"t": t, "reference": a[:, 0], "measurement": a[:, 1], "error": a[:, 2],
                         "output": a[:, 3], "state": a[:, 5].astype(np.uint8)}
        lost = int((seq[-1] - seq[0]) // n_dec + 1 - len(seq)) if len(seq) else 0
        return {"axes": out, "seq": seq, "t": t, "lost": lost, "dropped": dropped,
                "rate_hz": hello["rate_hz"], "decimate": n_dec}


def connect(url="http://127.0.0.1:8080", token=None, timeout=30.0):
    """A Gateway at url (the address `nanoloop serve` printed); token: its --token-file's."""
    return Gateway(url, token, timeout)
