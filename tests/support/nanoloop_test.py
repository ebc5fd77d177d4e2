"""Helpers of the Python integration tests (tests/integration/*/test_*.py): a nanoloopd on the
sim backend with the loopback Cyclone config and its own domain id, the `nanoloop` client, a
config copy under another daemon name, a free loopback port; every process started is ended
(SIGTERM, then SIGKILL) by stop_all(), which the tests call in `finally`."""

import os
import re
import signal
import socket
import subprocess
import sys
import time

SKIP = 77  # ctest's SKIP_RETURN_CODE for these tests

_procs = []


def skip(reason):
    print(f"SKIPPED: {reason}", flush=True)
    sys.exit(SKIP)


def loopback_env(config_dir):
    env = dict(os.environ)
    env["CYCLONEDDS_URI"] = "file://" + os.path.join(config_dir, "cyclonedds-loopback.xml")
    env.pop("NANOLOOP_DAEMON", None)
    env.pop("NANOLOOP_DOMAIN", None)
    return env


def config_copy(config_dir, name, daemon, out_dir, edits=()):
    """config/NAME with its `name:` replaced by daemon (and each (from, to) of edits)."""
    with open(os.path.join(config_dir, name)) as f:
        text = f.read()
    text, n = re.subn(r"(?m)^name: .*$", "name: " + daemon, text, count=1)
    assert n == 1, f"{name} has no name:"
    for old, new in edits:
        assert old in text, f"{name}: {old!r}"
        text = text.replace(old, new, 1)
    path = os.path.join(out_dir, daemon + ".yaml")
    with open(path, "w") as f:
        f.write(text)
    return path


def spawn(args, env, **kw):
    p = subprocess.Popen(args, env=env, start_new_session=True, **kw)
    _procs.append(p)
    return p


def stop(p, timeout=5.0):
    if p.poll() is not None:
        return
    try:
        os.killpg(p.pid, signal.SIGTERM)
    except ProcessLookupError:
        return
    try:
        p.wait(timeout)
    except subprocess.TimeoutExpired:
        os.killpg(p.pid, signal.SIGKILL)
        p.wait()


def stop_all():
    for p in reversed(_procs):
        stop(p)
    _procs.clear()


def run(args, env, timeout=20):
    return subprocess.run(args, env=env, capture_output=True, text=True, timeout=timeout)


def start_daemon(daemon_bin, client_bin, config, domain, name, env, log_path):
    log = open(log_path, "w")
    p = spawn([daemon_bin, "--config", config, "--domain", str(domain)], env,
              stdout=log, stderr=subprocess.STDOUT)
    until = time.monotonic() + 15
    while time.monotonic() < until:
        if p.poll() is not None:
            raise RuntimeError(f"nanoloopd exited {p.returncode}: see {log_path}")
        r = run([client_bin, "status", "--json", "--timeout", "1", "--domain", str(domain),
                 "--daemon", name], env)
        if r.returncode == 0:
            return p
    raise RuntimeError(f"nanoloopd {name} not seen on domain {domain} within 15 s")


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]
