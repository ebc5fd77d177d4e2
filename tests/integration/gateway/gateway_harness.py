"""nanoloopd on the simulated FSM and `nanoloop serve` on 127.0.0.1 with a free port, as the
gateway's tests and benchmark run them. Every process uses config/cyclonedds-loopback.xml and
the caller's own domain id (as tests/integration/dds does)."""

import atexit
import http.client
import json
import os
import re
import select
import shutil
import signal
import subprocess
import tempfile
import time
import urllib.error
import urllib.request

DAEMON_BIN = os.environ.get("NANOLOOPD_BIN", "build/daemon/nanoloopd")
CLIENT_BIN = os.environ.get("NANOLOOP_BIN", "build/daemon/nanoloop")
CONFIG_DIR = os.environ.get("NANOLOOP_CONFIG_DIR", "config")

os.environ["CYCLONEDDS_URI"] = "file://" + os.path.join(CONFIG_DIR, "cyclonedds-loopback.xml")
os.environ.pop("NANOLOOP_DAEMON", None)
os.environ.pop("NANOLOOP_DOMAIN", None)

TMP = tempfile.mkdtemp(prefix="nanoloop_gateway_")
atexit.register(shutil.rmtree, TMP, True)


def config_copy(name, daemon):
    """config/NAME with its name: replaced by daemon."""
    with open(os.path.join(CONFIG_DIR, name)) as f:
        text = f.read()
    text = re.sub(r"(?m)^name: .*$", "name: " + daemon, text, count=1)
    path = os.path.join(TMP, daemon + ".yaml")
    with open(path, "w") as f:
        f.write(text)
    return path


def run(args, timeout=30):
    return subprocess.run(args, capture_output=True, text=True, timeout=timeout)


def client(domain, daemon, *args, timeout=30):
    """`nanoloop ARGS --domain N --daemon NAME --timeout 5`."""
    return run([CLIENT_BIN, *args, "--domain", str(domain), "--daemon", daemon, "--timeout", "5"], timeout)


def stop(p):
    if p.poll() is None:
        p.send_signal(signal.SIGTERM)
        try:
            p.wait(5)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


class Daemon:
    def __init__(self, config, domain, name):
        self.name, self.domain, self.config = name, domain, config
        self.log = open(os.path.join(TMP, name + ".log"), "w+")
        self.p = subprocess.Popen([DAEMON_BIN, "--config", config, "--domain", str(domain)],
                                  stdout=self.log, stderr=subprocess.STDOUT)

    def ready(self, timeout=15):
        until = time.monotonic() + timeout
        while time.monotonic() < until and self.p.poll() is None:
            r = run([CLIENT_BIN, "status", "--json", "--timeout", "1", "--domain", str(self.domain),
                     "--daemon", self.name])
            if r.returncode == 0:
                return True
        return False

    def status(self):
        """This daemon's entry of `nanoloop status --json`."""
        r = client(self.domain, self.name, "status", "--json")
        assert r.returncode == 0, r.stderr
        for d in json.loads(r.stdout)["daemons"]:
            if d["name"] == self.name:
                return d
        raise AssertionError(f"{self.name} not in {r.stdout}")

    def text_log(self):
        self.log.flush()
        self.log.seek(0)
        return self.log.read()

    def stop(self):
        stop(self.p)


class Serve:
    """`nanoloop serve --listen 127.0.0.1:0` (or extra args); .url from its first line."""

    def __init__(self, domain, *extra, listen="127.0.0.1:0"):
        self.p = subprocess.Popen([CLIENT_BIN, "serve", "--listen", listen, "--domain", str(domain),
                                   "--timeout", "5", *extra],
                                  stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.first_line = ""
        ready, _, _ = select.select([self.p.stdout], [], [], 15)
        if ready:
            self.first_line = self.p.stdout.readline()
        m = re.search(r"listening on (http://\S+)", self.first_line)
        self.url = m.group(1) if m else None
        host_port = self.url[len("http://"):] if self.url else ""
        self.host, _, port = host_port.rpartition(":")
        self.port = int(port) if port else 0

    def wait_setups(self, names, timeout=10):
        """Until /api/setups lists every daemon of names as alive."""
        until = time.monotonic() + timeout
        while time.monotonic() < until:
            code, j = self.get("/api/setups")
            if code == 200 and all(any(s["daemon"] == n and s["alive"] for s in j["setups"]) for n in names):
                return j
            time.sleep(0.05)
        raise AssertionError(f"setups {names} not seen: {j}")

    def request(self, method, path, body=None, headers=None, raw=None, timeout=30):
        data = raw if raw is not None else (None if body is None else json.dumps(body).encode())
        req = urllib.request.Request(self.url + path, data=data, method=method, headers=headers or {})
        try:
            with urllib.request.urlopen(req, timeout=timeout) as r:
                return r.status, json.loads(r.read() or b"{}")
        except urllib.error.HTTPError as e:
            text = e.read()
            try:
                return e.code, json.loads(text)
            except ValueError:
                return e.code, {"raw": text.decode(errors="replace")}

    def get(self, path, **kw):
        return self.request("GET", path, **kw)

    def post(self, path, body=None, **kw):
        return self.request("POST", path, body if body is not None or "raw" in kw else {}, **kw)

    def connection(self):
        return http.client.HTTPConnection(self.host, self.port, timeout=10)

    def stop(self):
        stop(self.p)
        return self.p.stdout.read(), self.p.stderr.read()
