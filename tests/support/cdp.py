"""A small Chrome DevTools protocol client (Debian's python3-websocket) for the dashboard tests:
starts Debian's chromium headless on a fresh profile, attaches to its first page, evaluates
JavaScript, accepts (and records) confirm() dialogs, takes screenshots. Chromium is ended by
close() (SIGTERM, then SIGKILL), which the tests call in `finally`."""

import base64
import json
import os
import shutil
import signal
import subprocess
import threading
import time
import urllib.request

import websocket  # python3-websocket


def find_chromium():
    for name in ("chromium", "chromium-browser", "google-chrome"):
        p = shutil.which(name)
        if p:
            return p
    return None


class Browser:
    def __init__(self, exe, profile_dir, log_path, width=1400, height=1000):
        os.makedirs(profile_dir, exist_ok=True)
        port_file = os.path.join(profile_dir, "DevToolsActivePort")
        if os.path.exists(port_file):
            os.unlink(port_file)
        self.log = open(log_path, "w")
        args = [exe, "--headless=new", "--remote-debugging-port=0", "--user-data-dir=" + profile_dir,
                "--no-first-run", "--no-default-browser-check", "--disable-gpu",
                "--disable-extensions", "--disable-background-networking", "--mute-audio",
                "--disable-breakpad",
                f"--window-size={width},{height}", "about:blank"]
        if os.geteuid() == 0:
            args.insert(1, "--no-sandbox")  # chromium refuses to run as root with its sandbox
        self.proc = subprocess.Popen(args, stdout=self.log, stderr=subprocess.STDOUT,
                                     start_new_session=True)
        self.next_id = 0
        self.lock = threading.Lock()
        self.pending = {}
        self.dialogs = []       # messages of the dialogs accepted
        self.console = []       # console messages and exceptions of the page
        self.accept_dialogs = True
        try:
            self._attach(port_file, log_path)
            self.reader = threading.Thread(target=self._read, daemon=True)
            self.reader.start()
            self.call("Page.enable")
            self.call("Runtime.enable")
        except BaseException:
            self._kill()  # a browser that did not come up is not left behind
            self.log.close()
            raise

    def _attach(self, port_file, log_path):
        until = time.monotonic() + 30
        while not os.path.exists(port_file) or os.path.getsize(port_file) == 0:
            if self.proc.poll() is not None:
                raise RuntimeError(f"chromium exited {self.proc.returncode}: see {log_path}")
            if time.monotonic() > until:
                raise RuntimeError(f"chromium gave no DevTools port within 30 s: see {log_path}")
            time.sleep(0.05)
        port = int(open(port_file).read().split()[0])
        page = None
        while page is None and time.monotonic() < until:
            with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=5) as r:
                targets = json.load(r)
            page = next((t for t in targets if t.get("type") == "page"), None)
            if page is None:
                time.sleep(0.1)
        if page is None:
            raise RuntimeError("chromium has no page target")
        self.ws = websocket.create_connection(page["webSocketDebuggerUrl"], timeout=30,
                                              suppress_origin=True)

    def _read(self):
        while True:
            try:
                msg = json.loads(self.ws.recv())
            except Exception:
                break
            if "id" in msg:
                with self.lock:
                    slot = self.pending.get(msg["id"])
                if slot:
                    slot[1] = msg
                    slot[0].set()
            elif msg.get("method") == "Page.javascriptDialogOpening":
                self.dialogs.append(msg["params"].get("message", ""))
                self._send("Page.handleJavaScriptDialog", {"accept": self.accept_dialogs})
            elif msg.get("method") == "Runtime.consoleAPICalled":
                self.console.append(" ".join(str(a.get("value", a.get("description", "")))
                                             for a in msg["params"].get("args", [])))
            elif msg.get("method") == "Runtime.exceptionThrown":
                d = msg["params"]["exceptionDetails"]
                self.console.append("exception: " + d.get("exception", {}).get("description", d.get("text", "")))

    def _send(self, method, params=None):
        with self.lock:
            self.next_id += 1
            i = self.next_id
            ev = threading.Event()
            self.pending[i] = [ev, None]
        self.ws.send(json.dumps({"id": i, "method": method, "params": params or {}}))
        return i, ev

    def call(self, method, params=None, timeout=15):
        i, ev = self._send(method, params)
        if not ev.wait(timeout):
            raise TimeoutError(f"{method}: no answer within {timeout} s")
        with self.lock:
            msg = self.pending.pop(i)[1]
        if "error" in msg:
            raise RuntimeError(f"{method}: {msg['error']}")
        return msg.get("result", {})

    def navigate(self, url):
        self.call("Page.navigate", {"url": url})

    def eval(self, expr, timeout=15):
        """The value of a JavaScript expression (promises awaited)."""
        r = self.call("Runtime.evaluate", {"expression": expr, "returnByValue": True,
                                           "awaitPromise": True}, timeout)
        if "exceptionDetails" in r:
            raise RuntimeError(f"{expr}: {r['exceptionDetails']}")
        return r["result"].get("value")

    def wait_for(self, expr, timeout=10, what=None):
        """Polls expr until it is truthy; returns its value (TimeoutError naming `what`)."""
        until = time.monotonic() + timeout
        last = None
        while time.monotonic() < until:
            last = self.eval(expr)
            if last:
                return last
            time.sleep(0.1)
        raise TimeoutError(f"{what or expr}: not true within {timeout} s (last {last!r}); "
                           f"console: {self.console[-5:]}")

    def screenshot(self, path):
        data = self.call("Page.captureScreenshot", {"format": "png"})["data"]
        with open(path, "wb") as f:
            f.write(base64.b64decode(data))

    def close(self):
        try:
            self.ws.close()
        except Exception:
            pass
        self._kill()
        self.log.close()

    def _kill(self):
        if self.proc.poll() is None:
            try:
                os.killpg(self.proc.pid, signal.SIGTERM)
                self.proc.wait(5)
            except (ProcessLookupError, subprocess.TimeoutExpired):
                try:
                    os.killpg(self.proc.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                self.proc.wait()
