#!/usr/bin/env python3
"""A step on an axis through `nanoloop serve`, its metrics, and half a second of telemetry.

    nanoloop serve &                        # on the lab PC, next to nanoloopd
    daemon/gateway/python/example.py --url http://127.0.0.1:8080 --axis x
"""
import argparse
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import nanoloop_gateway as nl  # noqa: E402

p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
p.add_argument("--url", default="http://127.0.0.1:8080")
p.add_argument("--token", default=None, help="the gateway's token (its --token-file)")
p.add_argument("--daemon", default=None, help="default: the only daemon the gateway sees")
p.add_argument("--axis", default="x")
p.add_argument("--step", type=float, default=1e-4, help="step amplitude [SI units]")
args = p.parse_args()

g = nl.connect(args.url, token=args.token)
print("setups:", [(s["daemon"], s["axes"], s["rate_hz"]) for s in g.setups()])
d = g.daemon(args.daemon)
st = d.status()
print("states:", {a["name"]: a["state"] for a in st["axes"]})
d.arm(args.axis)
m = d.move(args.axis, f"step:amplitude={args.step}")
ax = m["axes"][args.axis]
print(f"step {args.step:g}: overshoot {ax['overshoot_pct']:.2f} %, settling {ax['settling_time_ms']:.3f} ms, "
      f"{m['samples']} samples, {m['lost_samples']} lost")
r = d.record(0.5, decimate=10)
x = r["axes"][args.axis]
print(f"recorded {len(r['t'])} samples at {r['rate_hz'] / r['decimate']:g} Hz, {r['lost']} lost; "
      f"rms error {float((x['error'] ** 2).mean()) ** 0.5:.3g}")
d.disarm(args.axis)
