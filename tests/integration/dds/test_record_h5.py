#!/usr/bin/env python3
"""`nanoloop record --csv F --h5 G` from one run of nanoloopd on the sim backend (domain 170,
loopback Cyclone config): every sample of the HDF5 file equals the CSV's (bit for bit: the CSV
prints doubles shortest-exact), and the attributes are the daemon's config (name, rate, axis
names, channels, units, controller method, the controller's parameters and coefficients from
its AxisInfo), its text, and nanoloop's version.
Usage: test_record_h5.py NANOLOOPD NANOLOOP CONFIG_DIR OUT_DIR VERSION"""

import os
import re
import subprocess
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", ".."))
from support import nanoloop_test as nt  # noqa: E402

try:
    import h5py
    import numpy as np
    import yaml
except ImportError as e:
    nt.skip(f"needs Debian's python3-h5py, python3-numpy and python3-yaml ({e})")

DOMAIN = 170
NAME = "h5-record"


def read_csv(path):
    with open(path) as f:
        names = f.readline().strip().split(",")
        rows = [line.strip().split(",") for line in f if line.strip() and not line.startswith("#")]
    cols = {}
    for i, n in enumerate(names):
        conv = int if n == "seq" or n.endswith("_state") else float
        cols[n] = [conv(r[i]) for r in rows]
    return cols


def main():
    daemon_bin, client_bin, config_dir, out_dir, version = sys.argv[1:6]
    os.makedirs(out_dir, exist_ok=True)
    env = nt.loopback_env(config_dir)
    cfg_path = nt.config_copy(config_dir, "fsm-pid-alpha.yaml", NAME, out_dir)
    with open(cfg_path) as f:
        cfg_text = f.read()
    cfg = yaml.safe_load(cfg_text)
    rate = float(cfg["loop"]["rate-hz"])
    axes = [a["name"] for a in cfg["axes"]]
    csv_path = os.path.join(out_dir, "record.csv")
    h5_path = os.path.join(out_dir, "record.h5")
    for p in (csv_path, h5_path):
        if os.path.exists(p):
            os.unlink(p)
    try:
        nt.start_daemon(daemon_bin, client_bin, cfg_path, DOMAIN, NAME, env,
                        os.path.join(out_dir, "nanoloopd.log"))
        common = ["--domain", str(DOMAIN), "--daemon", NAME, "--timeout", "10"]  # a loaded CI VM
        r = nt.run([client_bin, "arm", "x"] + common, env)
        assert r.returncode == 0, r.stderr
        # A triangle on x through the whole record: the traces are not constant.
        mv = nt.spawn([client_bin, "move", "x", "triangle:amplitude=1e-4,freq=20", "--for", "10"]
                      + common, env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        line = mv.stdout.readline()  # "NAME: ..." once the daemon accepted the move
        assert line.startswith(NAME + ":"), f"move: {line!r} {mv.stderr.read() if mv.poll() is not None else ''}"
        rec = nt.spawn([client_bin, "record", "--duration", "0.4", "--csv", csv_path, "--h5",
                        h5_path, "--config", cfg_path, "--json"] + common, env,
                       stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        out, err = rec.communicate(timeout=15)
        assert rec.returncode == 0, f"record exited {rec.returncode}: {err}"
    finally:
        nt.stop_all()

    csv = read_csv(csv_path)
    n = len(csv["seq"])
    assert n > 0.3 * rate, f"{n} samples in 0.4 s at {rate} Hz"
    with h5py.File(h5_path, "r") as f:
        # The daemon's config: its name, rate, axes, channels, units, controllers.
        assert f.attrs["daemon"] == cfg["name"], f.attrs["daemon"]
        assert f.attrs["rate_hz"] == rate, (f.attrs["rate_hz"], rate)
        assert f.attrs["domain"] == DOMAIN
        assert f.attrs["config_yaml"] == cfg_text
        assert f.attrs["config_file"] == cfg_path
        assert f.attrs["nanoloop_version"] == version, (f.attrs["nanoloop_version"], version)
        assert f.attrs["nanoloop_revision"] != ""
        assert f.attrs["samples"] == n
        assert sorted(k for k in f.keys() if k != "seq") == sorted(axes), list(f.keys())
        seq = f["seq"][...]
        assert seq.dtype == np.uint64
        assert list(seq) == csv["seq"]
        # Loss counts: what the sequence numbers say.
        assert f.attrs["lost_samples"] == int(np.sum(np.diff(seq) - 1)), f.attrs["lost_samples"]
        # The sim's FSM channels: mirror angle [rad] out of the sensor, coil current [A] in.
        unit_of = {"angle": "rad", "current": "A"}
        for a in cfg["axes"]:
            g = f[a["name"]]
            assert g.attrs["sensor"] == a["sensor"], g.attrs["sensor"]
            assert g.attrs["actuator"] == a["actuator"], g.attrs["actuator"]
            assert g.attrs["sensor_unit"] == unit_of[a["sensor"].split(".")[-1]]
            assert g.attrs["actuator_unit"] == unit_of[a["actuator"].split(".")[-1]]
            assert g.attrs["controller"] == a["controller"]["method"], g.attrs["controller"]
            # The daemon's AxisInfo: the config's design parameters with their units and the
            # discrete block at the loop period.
            for key in ("plant-gain", "plant-w0", "fc-hz", "alpha", "delay"):
                assert g.attrs["parameter." + key] == float(a["controller"][key]), key
            assert g.attrs["parameter.fc-hz.unit"] == "Hz"
            assert g.attrs["parameter.plant-w0.unit"] == "rad/s"
            assert g.attrs["controller_dt_s"] == 1.0 / rate
            order = int(g.attrs["controller_order"])
            assert g.attrs["controller_A"].shape == (order, order)
            assert g.attrs["controller_B"].shape == (order, 2)
            assert g.attrs["controller_revision"] == 1
            assert g["reference"].attrs["unit"] == g.attrs["sensor_unit"]
            assert g["output"].attrs["unit"] == g.attrs["actuator_unit"]
            assert g["t"].chunks is not None  # chunked, as written chunk by chunk
            name = a["name"]
            assert list(g["t"][...]) == csv["t_s"], f"{name}: t differs from the CSV"
            for col in ("reference", "measurement", "error", "output", "state"):
                got = g[col][...]
                want = csv[f"{name}_{col}"]
                assert len(got) == n, (name, col, len(got), n)
                bad = [k for k in range(n) if got[k] != want[k]]
                assert not bad, f"{name}/{col}: sample {bad[0]} is {got[bad[0]]!r}, CSV {want[bad[0]]!r}"
            assert g["state"].dtype == np.uint8
            # due_ns: the cycles' deadlines, one period (1/rate) apart but where a period was
            # skipped.
            due = g["due_ns"][...].astype(np.int64)
            d = np.diff(due)
            assert np.all(d > 0), "due_ns not increasing"
            period_ns = 1e9 / rate
            assert abs(float(np.median(d)) - period_ns) <= 1.0, (np.median(d), period_ns)
        # The triangle ran during the record: x's reference moved, within its amplitude.
        ref = f["x"]["reference"][...]
        assert 0 < np.ptp(ref) <= 2e-4 + 1e-12, np.ptp(ref)
        assert f["x"]["state"][-1] == 2  # RUNNING
    print(f"ok: {n} samples of {len(axes)} axes identical in {csv_path} and {h5_path}")


if __name__ == "__main__":
    main()
