// The nanoloop dashboard: talks to `nanoloop serve` (REST under /api, WebSockets under /ws; the
// contract is README "Dashboard and HTTP API"). Data from the daemon reaches the document only as
// textContent (never innerHTML): a daemon's or a config's text is shown, not run.
//
// Telemetry: binary frames are decoded on arrival into a ring buffer per setup; drawing happens
// in requestAnimationFrame, at most once per screen frame and only when new samples came.
// window.nanoloopStats exposes the page's own counters (frames, samples, redraws, the newest
// sample on screen) for tests and benchmarks (tests/bench/dashboard_latency.py).
"use strict";

(function () {
  const MAGIC = 0x4e4c5446;  // "NLTF"
  const HEADER = 32;
  const AXIS_BYTES = 48;
  const ENVELOPE_BYTES = 64;  // frame version 2: per axis min then max of the four channels
  const RING = 1 << 15;       // samples kept per setup (>= 5 s time base at <= 2000 samples/s)
  const MAX_POINTS = 800;     // points per trace drawn (about one per pixel; the ring is strided down to this)
  const CHANNELS = ["reference", "measurement", "error", "output"];
  const STATES = ["DISABLED", "ARMED", "RUNNING", "FAULT"];

  const params = new URLSearchParams(location.search);
  const token = params.get("token");

  const stats = {
    connected: false, status_connected: false, daemon: null, lost: false,
    frames: 0, samples: 0, frames_dropped: 0, samples_lost: 0, bad_frames: 0,
    rafs: 0, draws: 0, fps: 0, draw_ms_total: 0,  // time spent building and drawing the plots
    last_drawn: null,        // {seq, due_ns, t, wall_ms}: the newest sample drawn, and when
    draw_log: [],            // the last 600 of those
    last_reply: null, last_metrics: null, status_updates: 0,
    arrive_log: [],          // the last 600 frames: {due_ns of its newest sample, wall_ms on arrival}
    envelope: false,         // the frames carry min/max envelopes (version 2)
    histograms: { wake: null, exec: null, draws: 0 },  // what the loop-health bars show
    controllers: {}, bode: {}, ident: {}, record: null,  // the design view and recording (tests)
  };
  window.nanoloopStats = stats;

  const $ = (id) => document.getElementById(id);
  // Only a changed text touches the document (the counters are set on every animation frame:
  // an unchanged write would still cost a style and layout pass).
  const text = (el, s) => {
    const v = s === undefined || s === null ? "" : String(s);
    if (el.textContent !== v) el.textContent = v;
  };

  function apiHeaders(extra) {
    const h = Object.assign({}, extra || {});
    if (token) h["Authorization"] = "Bearer " + token;
    return h;
  }
  function wsUrl(path) {
    const u = new URL(path, location.href);
    u.protocol = location.protocol === "https:" ? "wss:" : "ws:";
    if (token) u.searchParams.set("token", token);
    return u.toString();
  }
  async function api(method, path, body) {
    const init = { method, headers: apiHeaders(body ? { "Content-Type": "application/json" } : {}) };
    if (body !== undefined) init.body = JSON.stringify(body);
    const r = await fetch(path, init);
    let j = null;
    try { j = await r.json(); } catch (e) { j = { error: "not JSON (HTTP " + r.status + ")" }; }
    return { status: r.status, body: j };
  }
  function showError(msg) {
    const e = $("error");
    text(e, msg);
    e.hidden = !msg;
  }
  function fmtNs(ns) {
    if (ns === undefined || ns === null) return "";
    return ns >= 1e6 ? (ns / 1e6).toFixed(2) + " ms" : (ns / 1e3).toFixed(1) + " µs";
  }
  function tick(v) {
    const x = Number(v);
    return x !== 0 && Math.abs(x) < 1e-2 ? x.toExponential(1) : x.toPrecision(3);
  }
  function fmtNum(v, unit) {
    if (typeof v !== "number" || !isFinite(v)) return v === undefined ? "" : String(v);
    return v.toPrecision(6) + (unit ? " " + unit : "");
  }

  // ---- the ring of decoded samples -------------------------------------------------------------
  class Ring {
    constructor(nAxes) {
      this.n = nAxes; this.head = 0; this.count = 0; this.version = 0;
      this.seq = new Float64Array(RING); this.t = new Float64Array(RING); this.due = new Float64Array(RING);
      this.ch = []; this.state = []; this.lo = []; this.hi = [];
      for (let a = 0; a < nAxes; ++a) {
        this.ch.push(CHANNELS.map(() => new Float64Array(RING)));
        this.lo.push(CHANNELS.map(() => new Float64Array(RING)));  // the envelope of what a
        this.hi.push(CHANNELS.map(() => new Float64Array(RING)));  // sample stands for
        this.state.push(new Uint8Array(RING));
      }
    }
    // Index of the i-th oldest sample kept.
    at(i) { return (this.head - this.count + i + RING) % RING; }
  }

  // ---- per setup state ----------------------------------------------------------------------------
  let current = null;   // {daemon, axes: [names], units, ring, ws, statusWs, views: {axis: View}}

  function decodeFrame(buf) {
    const dv = new DataView(buf);
    const version = buf.byteLength >= HEADER ? dv.getUint16(4, true) : 0;
    if (buf.byteLength < HEADER || dv.getUint32(0, true) !== MAGIC || (version !== 1 && version !== 2)) {
      ++stats.bad_frames; return;
    }
    const nAxes = dv.getUint16(6, true);
    const n = dv.getUint32(8, true);
    const envBytes = version === 2 ? ENVELOPE_BYTES : 0;
    const rec = 24 + (AXIS_BYTES + envBytes) * nAxes;
    if (buf.byteLength !== HEADER + n * rec || !current || nAxes !== current.axes.length) {
      ++stats.bad_frames; return;
    }
    stats.frames_dropped = Number(dv.getBigUint64(16, true));
    stats.samples_lost = Number(dv.getBigUint64(24, true));
    const r = current.ring;
    let off = HEADER;
    for (let k = 0; k < n; ++k, off += rec) {
      const i = r.head;
      r.seq[i] = Number(dv.getBigUint64(off, true));
      r.t[i] = dv.getFloat64(off + 8, true);
      r.due[i] = Number(dv.getBigUint64(off + 16, true));
      for (let a = 0; a < nAxes; ++a) {
        const o = off + 24 + a * AXIS_BYTES;
        const ch = r.ch[a];
        ch[0][i] = dv.getFloat64(o, true);
        ch[1][i] = dv.getFloat64(o + 8, true);
        ch[2][i] = dv.getFloat64(o + 16, true);
        ch[3][i] = dv.getFloat64(o + 24, true);
        r.state[a][i] = dv.getUint8(o + 40);
        if (envBytes) {
          const e = off + 24 + nAxes * AXIS_BYTES + a * ENVELOPE_BYTES;
          for (let c = 0; c < 4; ++c) {
            r.lo[a][c][i] = dv.getFloat64(e + 8 * c, true);
            r.hi[a][c][i] = dv.getFloat64(e + 32 + 8 * c, true);
          }
        } else {
          for (let c = 0; c < 4; ++c) { r.lo[a][c][i] = ch[c][i]; r.hi[a][c][i] = ch[c][i]; }
        }
      }
      r.head = (r.head + 1) % RING;
      if (r.count < RING) ++r.count;
    }
    r.version++;
    stats.frames++;
    stats.samples += n;
    stats.envelope = version === 2;
    if (n > 0) {
      stats.arrive_log.push({ due_ns: r.due[(r.head + RING - 1) % RING], wall_ms: Date.now() });
      if (stats.arrive_log.length > 600) stats.arrive_log.shift();
    }
  }

  // ---- one axis: scope, panel, buttons -------------------------------------------------------
  class View {
    constructor(name, index, units) {
      this.name = name; this.index = index; this.units = units || {};
      const root = $("axis-template").content.firstElementChild.cloneNode(true);
      root.id = "axis-" + name;
      this.root = root;
      this.q = (c) => root.querySelector("." + c);
      text(this.q("axis-name"), "axis " + name);
      $("axes").appendChild(root);
      this.paused = false; this.drawnVersion = -1; this.window = null; this.cursors = [];
      this.triggerT = null;
      const su = this.units.sensor_unit || "", au = this.units.actuator_unit || "";
      this.graph = new Dygraph(this.q("scope"), [[0, 0, 0, 0, 0]], {
        labels: ["t", "reference", "measurement", "error", "output"],
        xlabel: "loop time [s]", ylabel: "[" + su + "]", y2label: "output [" + au + "]",
        series: { output: { axis: "y2" } },
        axes: {
          y: { axisLabelWidth: 70, axisLabelFormatter: tick },
          y2: { independentTicks: true, axisLabelWidth: 60, axisLabelFormatter: tick },
        },
        colors: ["#1565c0", "#2e7d32", "#c62828", "#6a1b9a"],
        legend: "always", labelsSeparateLines: false, animatedZooms: false,
        clickCallback: (e, x) => this.cursor(e, x),
        underlayCallback: (ctx, area, g) => { this.drawEnvelope(ctx, area, g); this.drawCursors(ctx, area, g); },
      });
      this.q("pause").addEventListener("click", () => {
        this.paused = !this.paused;
        text(this.q("pause"), this.paused ? "run" : "pause");
      });
      this.q("export").addEventListener("click", () => this.download());
      this.q("cursor-clear").addEventListener("click", () => { this.cursors = []; this.showCursors(); this.graph.updateOptions({}); });
      this.bindButtons();
      this.q("ident-file").addEventListener("change", (e) => this.loadIdent(e.target.files[0]));
      this.loadController();
    }

    timebase() { return parseFloat(this.q("timebase").value); }

    // The samples to show: the last time base, or, with a trigger, the window around the newest
    // trigger event that has a full window after its pre-trigger tenth.
    selectWindow(r) {
      if (r.count === 0) return null;
      const tb = this.timebase();
      const newest = r.t[r.at(r.count - 1)];
      const mode = this.q("trig-mode").value;
      if (mode === "off") return { t0: newest - tb, t1: newest, trig: null };
      const ch = CHANNELS.indexOf(this.q("trig-channel").value);
      const lvl = parseFloat(this.q("trig-level").value) || 0;
      const a = this.index;
      const pre = 0.1 * tb;
      // Search backwards for the newest event with the whole window after it received.
      for (let i = r.count - 1; i > 0; --i) {
        const k = r.at(i), kp = r.at(i - 1);
        const tk = r.t[k];
        if (tk - pre + tb > newest) continue;
        let hit = false;
        if (mode === "move") {
          const ref = r.ch[a][0];
          hit = ref[k] !== ref[kp] && (i < 2 || ref[kp] === ref[r.at(i - 2)]);
        } else {
          const v = r.ch[a][ch];
          hit = mode === "rising" ? v[kp] < lvl && v[k] >= lvl : v[kp] > lvl && v[k] <= lvl;
        }
        if (hit) return { t0: tk - pre, t1: tk - pre + tb, trig: tk };
      }
      return this.window && this.window.trig !== null ? this.window : null;  // hold the last event
    }

    rows(r, w) {
      const out = [];
      const a = this.index;
      // The ring is in loop-time order: the window's ends by bisection, not a scan of the ring.
      const bisect = (before) => {  // the first i for which before(r.t) is false
        let lo = 0, hi = r.count;
        while (lo < hi) { const m = (lo + hi) >> 1; if (before(r.t[r.at(m)])) lo = m + 1; else hi = m; }
        return lo;
      };
      const first = bisect((t) => t < w.t0);
      const last = bisect((t) => t <= w.t1) - 1;
      if (first >= r.count || last < first) return { data: out, newest: -1 };
      const stride = Math.max(1, Math.ceil((last - first + 1) / MAX_POINTS));
      const ch = r.ch[a], lo = r.lo[a], hi = r.hi[a];
      // The envelope of every sample a drawn point stands for (its stride of the ring, and the
      // daemon's decimation before that): spikes stay visible. Per channel min and max, in
      // arrays made once per view (no arrays per point and redraw for the collector).
      if (!this.env) {
        const mk = () => new Float64Array(MAX_POINTS + 2);
        this.env = { n: 0, lo: [mk(), mk(), mk(), mk()], hi: [mk(), mk(), mk(), mk()] };
      }
      const env = this.env;
      env.n = 0;
      const pushEnv = (from, to) => {
        for (let c = 0; c < 4; ++c) {
          let l = lo[c][r.at(from)], h = hi[c][r.at(from)];
          for (let j = from + 1; j <= to; ++j) {
            const kj = r.at(j);
            if (lo[c][kj] < l) l = lo[c][kj];
            if (hi[c][kj] > h) h = hi[c][kj];
          }
          env.lo[c][env.n] = l; env.hi[c][env.n] = h;
        }
        env.n++;
      };
      for (let i = first; i <= last; i += stride) {
        const k = r.at(i);
        out.push([r.t[k], ch[0][k], ch[1][k], ch[2][k], ch[3][k]]);
        pushEnv(i, Math.min(last, i + stride - 1));
      }
      const kl = r.at(last);
      if ((last - first) % stride !== 0) {
        out.push([r.t[kl], ch[0][kl], ch[1][kl], ch[2][kl], ch[3][kl]]);
        pushEnv(last, last);
      }
      return { data: out, newest: kl, first, last };
    }

    draw(r) {
      if (this.paused || r.version === this.drawnVersion) return null;
      this.drawnVersion = r.version;
      const w = this.selectWindow(r);
      const ts = this.q("trig-state");
      if (!w) { text(ts, "waiting for trigger"); return null; }
      text(ts, w.trig === null ? "" : "triggered at t = " + w.trig.toFixed(4) + " s");
      if (this.window && w.trig !== null && this.window.trig === w.trig && this.window.t0 === w.t0) return null;
      this.window = w;
      const { data, newest } = this.rows(r, w);
      if (data.length === 0) return null;
      this.visible = data;
      const env = this.env;
      // The value ranges hold the envelopes too (dygraphs sizes its axes to the lines only).
      const range = (c0, c1) => {
        let lo = Infinity, hi = -Infinity;
        for (let c = c0; c <= c1; ++c) {
          for (let i = 0; i < env.n; ++i) { lo = Math.min(lo, env.lo[c][i]); hi = Math.max(hi, env.hi[c][i]); }
        }
        const pad = hi > lo ? 0.05 * (hi - lo) : Math.max(Math.abs(hi) * 0.05, 1e-12);
        return [lo - pad, hi + pad];
      };
      this.graph.updateOptions({ file: data, dateWindow: [w.t0, w.t1],
                                 axes: { y: { valueRange: range(0, 2) }, y2: { valueRange: range(3, 3) } } });
      return newest;
    }

    cursor(e, x) {
      if (e.shiftKey) this.cursors[1] = x; else this.cursors[0] = x;
      this.showCursors();
      this.graph.updateOptions({});
    }
    valueAt(x) {
      const d = this.visible || [];
      let best = null;
      for (const row of d) if (best === null || Math.abs(row[0] - x) < Math.abs(best[0] - x)) best = row;
      return best;
    }
    showCursors() {
      const parts = [];
      const su = this.units.sensor_unit || "";
      ["A", "B"].forEach((n, i) => {
        const x = this.cursors[i];
        if (x === undefined) return;
        const row = this.valueAt(x);
        parts.push(n + ": t = " + x.toFixed(5) + " s" + (row ? ", measurement " + fmtNum(row[2], su) : ""));
      });
      if (this.cursors[0] !== undefined && this.cursors[1] !== undefined) {
        const dt = this.cursors[1] - this.cursors[0];
        const ra = this.valueAt(this.cursors[0]), rb = this.valueAt(this.cursors[1]);
        parts.push("Δt = " + (dt * 1e3).toFixed(3) + " ms" + (dt !== 0 ? " (1/Δt = " + (1 / Math.abs(dt)).toPrecision(4) + " Hz)" : "") +
                   (ra && rb ? ", Δmeasurement = " + fmtNum(rb[2] - ra[2], su) : ""));
      }
      text(this.q("cursor-text"), parts.join("; "));
    }
    // The band of each trace: min..max of the samples each drawn point stands for (a canvas
    // path: much cheaper than dygraphs' customBars).
    drawEnvelope(ctx, area, g) {
      const env = this.env, d = this.visible;
      if (!env || !d || env.n === 0 || env.n !== d.length) return;
      const n = env.n;
      const colors = ["#1565c0", "#2e7d32", "#c62828", "#6a1b9a"];
      ctx.save();
      ctx.globalAlpha = 0.3;
      // One fill per trace: its maxima left to right, its minima back; at least a pixel high
      // where a point's envelope is wider than the point.
      const xs = d.map((row) => g.toDomXCoord(row[0]));
      const y0 = new Float64Array(n), y1 = new Float64Array(n);
      for (let c = 0; c < 4; ++c) {
        ctx.fillStyle = colors[c];
        const axis = c === 3 ? 1 : 0;
        let wide = false;
        for (let i = 0; i < n; ++i) {
          const lo = env.lo[c][i], hi = env.hi[c][i];
          y0[i] = g.toDomYCoord(hi, axis); y1[i] = g.toDomYCoord(lo, axis);
          if (hi > lo) { wide = true; if (y1[i] - y0[i] < 1) y1[i] = y0[i] + 1; }
        }
        if (!wide) continue;
        ctx.beginPath();
        ctx.moveTo(xs[0] - 1, y0[0]);
        for (let i = 0; i < n; ++i) ctx.lineTo(xs[i], y0[i]);
        ctx.lineTo(xs[n - 1] + 1, y0[n - 1]);
        ctx.lineTo(xs[n - 1] + 1, y1[n - 1]);
        for (let i = n - 1; i >= 0; --i) ctx.lineTo(xs[i], y1[i]);
        ctx.lineTo(xs[0] - 1, y1[0]);
        ctx.closePath();
        ctx.fill();
      }
      ctx.restore();
    }
    drawCursors(ctx, area, g) {
      ctx.save();
      ctx.strokeStyle = "#ff6f00";
      ctx.setLineDash([4, 3]);
      for (const x of this.cursors) {
        if (x === undefined) continue;
        const px = g.toDomXCoord(x);
        ctx.beginPath(); ctx.moveTo(px, area.y); ctx.lineTo(px, area.y + area.h); ctx.stroke();
      }
      ctx.restore();
    }

    // The visible window as CSV (what is drawn, at the drawn resolution).
    csv() {
      const su = this.units.sensor_unit || "", au = this.units.actuator_unit || "";
      const lines = ["# nanoloop dashboard: daemon " + (current ? current.daemon : "") + ", axis " + this.name +
                     "; reference, measurement, error [" + su + "], output [" + au + "]",
                     "t_s,reference,measurement,error,output"];
      for (const row of this.visible || []) lines.push(row.join(","));
      return lines.join("\n") + "\n";
    }
    download() {
      const blob = new Blob([this.csv()], { type: "text/csv" });
      const a = document.createElement("a");
      a.href = URL.createObjectURL(blob);
      a.download = "nanoloop-" + (current ? current.daemon : "") + "-" + this.name + ".csv";
      document.body.appendChild(a); a.click(); a.remove();
      setTimeout(() => URL.revokeObjectURL(a.href), 1000);
    }

    status(ax) {
      const st = this.q("state");
      text(st, ax.state);
      st.className = "state " + ax.state;
      text(this.q("fault"), ax.fault);
      text(this.q("controller"), ax.controller);
      text(this.q("reference"), fmtNum(ax.reference, ax.sensor_unit));
      text(this.q("measurement"), fmtNum(ax.measurement, ax.sensor_unit));
      text(this.q("output"), fmtNum(ax.output, ax.actuator_unit));
      text(this.q("sensor"), ax.sensor + " [" + ax.sensor_unit + "]");
      text(this.q("actuator"), ax.actuator + " [" + ax.actuator_unit + "]");
      if (this.controllerName !== undefined && this.controllerName !== ax.controller) this.loadController();
      this.controllerName = ax.controller;
    }

    reply(res) {
      const el = this.q("reply");
      const r = res.body && res.body.reply ? res.body.reply : res.body;
      let msg;
      if (r && typeof r.code === "number") {
        msg = (r.code === 0 ? "accepted" : "refused") + (r.message ? ": " + r.message : "");
      } else {
        msg = "error (HTTP " + res.status + "): " + (r && r.error ? r.error : JSON.stringify(r));
      }
      el.className = "reply " + (res.status === 200 ? "ok" : "refused");
      text(el, msg);  // the daemon's message verbatim, as text
      stats.last_reply = { axis: this.name, status: res.status, message: msg, body: res.body };
    }

    async send(verb, body, question) {
      if (question && !window.confirm(question)) { text(this.q("reply"), "cancelled"); return null; }
      text(this.q("reply"), verb + "…");
      this.q("reply").className = "reply";
      try {
        const res = await api("POST", "/api/setups/" + encodeURIComponent(current.daemon) + "/axes/" +
                              encodeURIComponent(this.name) + "/" + verb, body || {});
        this.reply(res);
        return res;
      } catch (e) {
        this.reply({ status: 0, body: { error: String(e) } });
        return null;
      }
    }

    bindButtons() {
      const d = () => (current ? current.daemon : "");
      const su = () => this.units.sensor_unit || "";
      this.q("arm").addEventListener("click", () =>
        this.send("arm", {}, "Arm axis " + this.name + " of " + d() + "? The loop will drive its actuator."));
      this.q("disarm").addEventListener("click", () => this.send("disarm", {}));
      this.q("reset").addEventListener("click", () =>
        this.send("reset", {}, "Reset the fault of axis " + this.name + " of " + d() + "?"));
      this.q("stop").addEventListener("click", () => this.send("stop", {}));
      this.q("setpoint").addEventListener("click", () => {
        const v = parseFloat(this.q("sp-value").value);
        if (!isFinite(v)) { text(this.q("reply"), "set-point: not a number: " + this.q("sp-value").value); return; }
        this.send("setpoint", { value: v }, "Move axis " + this.name + " of " + d() + " to " + v + " " + su() + "?");
      });
      this.q("step").addEventListener("click", async () => {
        const amp = parseFloat(this.q("step-amp").value);
        if (!isFinite(amp)) { text(this.q("reply"), "step: not a number: " + this.q("step-amp").value); return; }
        this.q("trig-mode").value = "move";  // the scope shows the step from its start
        const res = await this.send("move", { spec: "step:amplitude=" + amp },
                                    "Step axis " + this.name + " of " + d() + " by " + amp + " " + su() + "?");
        if (res && res.status === 200 && res.body.metrics) this.metrics(res.body.metrics);
      });
    }

    metrics(m) {
      stats.last_metrics = m;
      const t = this.q("metrics");
      t.replaceChildren();
      const ax = m.axes && m.axes[this.name] ? m.axes[this.name] : {};
      const rows = [["samples", m.samples], ["lost samples", m.lost_samples]];
      for (const [k, v] of Object.entries(ax)) rows.push([k, v]);
      for (const [k, v] of rows) {
        const tr = document.createElement("tr");
        const th = document.createElement("th"); text(th, k);
        const td = document.createElement("td"); text(td, typeof v === "number" ? v.toPrecision(6) : v);
        td.dataset.key = k;
        if (typeof v === "number") td.dataset.value = String(v);
        tr.append(th, td); t.append(tr);
      }
    }

    // ---- the axis panel's controller and the design view (GET .../axes/{a}/controller) ----
    async loadController() {
      const note = this.q("design-note");
      let res;
      try {
        res = await api("GET", "/api/setups/" + encodeURIComponent(current.daemon) + "/axes/" +
                        encodeURIComponent(this.name) + "/controller");
      } catch (e) { text(note, "controller: " + e); return; }
      if (res.status !== 200) {
        text(note, "the gateway offers no controller data for this axis (HTTP " + res.status + "): " +
             (res.body && res.body.error ? res.body.error : ""));
        return;
      }
      this.controllerInfo = res.body || {};
      this.infoRevision = this.controllerInfo.revision;
      stats.controllers[this.name] = this.controllerInfo;
      this.showParams(this.controllerInfo);
      this.design(this.controllerInfo);
    }

    // Parameters with their units, then the limits (in the axis's units), rate, filters.
    showParams(c) {
      const t = this.q("params");
      t.replaceChildren();
      const su = c.sensor_unit || this.units.sensor_unit || "", au = c.actuator_unit || this.units.actuator_unit || "";
      const row = (group, k, v, unit) => {
        const tr = document.createElement("tr");
        tr.className = group;
        const th = document.createElement("th"); text(th, k);
        const td = document.createElement("td");
        const shown = v === null || v === undefined ? "none" : (typeof v === "number" ? v.toPrecision(6) : String(v));
        text(td, shown + (unit && v !== null && v !== undefined ? " " + unit : ""));
        td.dataset.key = k;
        if (typeof v === "number") td.dataset.value = String(v);
        td.dataset.unit = unit || "";
        tr.append(th, td); t.append(tr);
      };
      row("method", "method", c.method, "");
      for (const p of c.parameters || []) row("param", p.key, p.value, p.unit);
      const l = c.limits || {};
      row("limit", "reference min", l.reference_min, su);
      row("limit", "reference max", l.reference_max, su);
      row("limit", "slew", l.slew_per_s, su + "/s");
      row("limit", "output min", l.output_min, au);
      row("limit", "output max", l.output_max, au);
      row("limit", "following error", l.following_error_max, su);
      row("limit", "saturation time", l.saturation_max_s === 0 ? "off" : l.saturation_max_s, l.saturation_max_s === 0 ? "" : "s");
      row("rate", "loop rate", c.rate_hz, "Hz");
      for (const f of c.filters || []) row("filter", "filter", f.text, "");
      if (c.coefficients) row("coefficients", "discrete order", c.coefficients.order, "");
      if (c.revision !== undefined) row("revision", "info revision", c.revision, "");
    }

    // Bode (magnitude, phase) of L = P C and of the controller C, the design plant P and, from an
    // identification file, the measured and fitted plant; and the closed loop's step.
    design(c) {
      const note = this.q("design-note");
      const missing = [];
      const b = c.bode;
      const su = c.sensor_unit || "", au = c.actuator_unit || "";
      const a = c.analysis || {};
      if (b && Array.isArray(b.f_hz) && Array.isArray(b.loop_mag_db)) {
        const series = [
          { name: "L = P C", f: b.f_hz, mag: b.loop_mag_db, ph: b.loop_phase_deg },
          { name: "C [" + au + "/" + su + "]", f: b.f_hz, mag: b.controller_mag_db, ph: b.controller_phase_deg },
          { name: "P design [" + su + "/" + au + "]", f: b.f_hz, mag: b.plant_mag_db, ph: b.plant_phase_deg },
        ];
        if (this.ident) for (const s of this.ident.series) series.push(s);
        this.bodeSeries = series;
        const rows = mergeRows(series, "mag"), rowsPh = mergeRows(series, "ph");
        const labels = ["f [Hz]"].concat(series.map((s) => s.name));
        const opts = (ylabel, title) => ({
          labels, xlabel: "frequency [Hz]", ylabel, title, logscale: false, connectSeparatedPoints: true,
          axes: { x: { logscale: true, axisLabelFormatter: tick }, y: { axisLabelWidth: 50 } },
          legend: "always", labelsSeparateLines: true, drawPoints: false,
          series: Object.fromEntries(series.filter((s) => s.points).map((s) => [s.name, { strokeWidth: 0, drawPoints: true, pointSize: 2 }])),
        });
        if (this.bodeMag) { this.bodeMag.destroy(); this.bodePh.destroy(); }
        this.bodeMag = new Dygraph(this.q("bode-mag"), rows, opts("magnitude [dB]", "Bode: magnitude"));
        this.bodePh = new Dygraph(this.q("bode-phase"), rowsPh, opts("phase [deg] (unwrapped)", "Bode: phase"));
        stats.bode[this.name] = { points: rows.length, series: labels.slice(1) };
      } else missing.push("Bode data (bode.f_hz, loop_mag_db, loop_phase_deg)");
      const s = c.step;
      if (s && Array.isArray(s.t_s) && Array.isArray(s.y)) {
        if (this.stepGraph) this.stepGraph.destroy();
        this.stepGraph = new Dygraph(this.q("step-plot"), s.t_s.map((t, i) => [t, s.y[i]]), {
          labels: ["t [s]", "y / r"], xlabel: "time after the step [s]", ylabel: "y / step [" + su + "/" + su + "]",
          title: "closed-loop step on the design plant", axes: { x: { axisLabelFormatter: tick } },
        });
      } else missing.push("a step response (step.t_s, y)");
      const m = this.q("margins");
      text(m, a.margins ? (a.stable ? "stable" : "UNSTABLE") + "; " + a.margins +
           " (sampled loop at " + c.rate_hz + " Hz on the design plant)" : (c.analysis_error || ""));
      text(note, missing.length ? "not offered by the gateway: " + missing.join(", ") : (this.identNote || ""));
    }

    // An identification file (`nanoloop identify --save MODEL.json`, or its --json output): the
    // measured plant response (frf.freq_hz, re, im) as points and the fitted model as a curve.
    async loadIdent(file) {
      const MAX_BYTES = 4 << 20;
      try {
        if (!file) return;
        if (file.size > MAX_BYTES) throw new Error(file.name + ": " + file.size + " bytes; allowed: at most " + MAX_BYTES);
        const j = JSON.parse(await file.text());
        this.ident = parseIdent(j, file.name, this.controllerInfo && this.controllerInfo.bode ? this.controllerInfo.bode.f_hz : null);
        this.identNote = file.name + ": " + this.ident.note;
      } catch (e) {
        this.ident = null;
        this.identNote = "identification file: " + (e && e.message ? e.message : e);
      }
      stats.ident[this.name] = this.ident ? this.ident.series.map((s) => s.name) : this.identNote;
      if (this.controllerInfo) this.design(this.controllerInfo);
      else text(this.q("design-note"), this.identNote);
    }
  }

  // Rows for dygraphs from series on different frequency grids: the union of the frequencies,
  // null where a series has no value.
  function mergeRows(series, key) {
    const at = new Map();
    series.forEach((s, i) => {
      const ys = s[key];
      if (!Array.isArray(s.f) || !Array.isArray(ys)) return;
      s.f.forEach((f, k) => {
        if (!(f > 0) || typeof ys[k] !== "number" || !isFinite(ys[k])) return;
        if (!at.has(f)) at.set(f, new Array(series.length).fill(null));
        at.get(f)[i] = ys[k];
      });
    });
    return [...at.keys()].sort((a, b) => a - b).map((f) => [f].concat(at.get(f)));
  }

  function unwrapDeg(re, im) {
    const out = [];
    let prev = 0;
    for (let i = 0; i < re.length; ++i) {
      let p = Math.atan2(im[i], re[i]) * 180 / Math.PI;
      if (i > 0) p += 360 * Math.round((prev - p) / 360);
      out.push(p); prev = p;
    }
    return out;
  }

  // The model file's plant at s = j w (README "Identify the plant": second-order, modal, mass;
  // the delay includes the hold's half sample, as the sampled design plant's phase does).
  function modelResponse(m, f) {
    const re = [], im = [];
    const num = (x) => { const v = Number(x); if (!isFinite(v)) throw new Error("model: " + x + " is not a number"); return v; };
    const delay = num(m.delay || 0);
    for (const fh of f) {
      const w = 2 * Math.PI * fh;
      let hr = 0, hi = 0;
      const addFrac = (nr, ni, dr, di) => { const d = dr * dr + di * di; hr += (nr * dr + ni * di) / d; hi += (ni * dr - nr * di) / d; };
      if (m.kind === "second-order") {
        const K = num(m["plant-gain"]), w0 = num(m["plant-w0"]), z = num(m["plant-zeta"]);
        addFrac(K * w0, 0, w0 * w0 - w * w, 2 * z * w0 * w);
      } else if (m.kind === "modal") {
        if (!Array.isArray(m.modes) || m.modes.length === 0) throw new Error("model: modes: missing; allowed: [[sigma2, a1, w2], ...]");
        for (const md of m.modes) addFrac(num(md[0]), 0, num(md[2]) - w * w, num(md[1]) * w);
      } else if (m.kind === "mass") {
        addFrac(1, 0, -num(m.mass) * w * w, 0);
      } else throw new Error("model: kind: " + JSON.stringify(m.kind) + " is not allowed (second-order, modal, mass)");
      const c = Math.cos(-w * delay), s = Math.sin(-w * delay);
      re.push(hr * c - hi * s); im.push(hr * s + hi * c);
    }
    return { re, im };
  }

  function parseIdent(j, name, grid) {
    if (!j || typeof j !== "object") throw new Error("not a JSON object");
    const model = j.model && typeof j.model === "object" ? j.model : (j.kind ? j : null);
    const series = [];
    const notes = [];
    const frf = j.frf;
    if (frf && Array.isArray(frf.freq_hz) && Array.isArray(frf.re) && Array.isArray(frf.im)) {
      const n = Math.min(frf.freq_hz.length, frf.re.length, frf.im.length, 100000);
      const f = frf.freq_hz.slice(0, n).map(Number), re = frf.re.slice(0, n).map(Number), im = frf.im.slice(0, n).map(Number);
      series.push({ name: "P measured", f, mag: re.map((r, i) => 20 * Math.log10(Math.hypot(r, im[i]))), ph: unwrapDeg(re, im), points: true });
      notes.push(n + " measured lines");
    } else notes.push("no measured response in the file (frf.freq_hz, re, im)");
    if (model) {
      const f = grid && grid.length ? grid : (series.length ? series[0].f : []);
      const h = modelResponse(model, f);
      series.push({ name: "P fitted (" + model.kind + ")", f, mag: h.re.map((r, i) => 20 * Math.log10(Math.hypot(r, h.im[i]))), ph: unwrapDeg(h.re, h.im) });
      notes.push("fitted " + model.kind + " model");
    } else notes.push("no model in the file (kind, or model.kind)");
    if (series.length === 0) throw new Error("neither a measured response nor a model");
    return { series, note: notes.join(", ") };
  }

  // ---- HDF5 recording: POST .../record, poll GET .../record/{id}, download the file ----------
  async function recordH5() {
    const st = $("rec-state");
    if (!current) return;
    const daemon = current.daemon;
    const body = { seconds: parseFloat($("rec-seconds").value), decimate: parseFloat($("rec-decimate").value) };
    text(st, "starting…");
    stats.record = { state: "starting" };
    try {
      const res = await api("POST", "/api/setups/" + encodeURIComponent(daemon) + "/record", body);
      if (res.status !== 202) throw new Error((res.body && res.body.error) || ("HTTP " + res.status));
      const id = res.body.id;
      stats.record = { state: "recording", id, seconds: res.body.seconds };
      for (;;) {
        await new Promise((r) => setTimeout(r, 250));
        const r = await fetch(res.body.url, { headers: apiHeaders() });
        if (r.status === 202) {
          const j = await r.json();
          text(st, "recording " + id + ": " + j.samples + " samples");
          continue;
        }
        if (r.status !== 200) {
          let j = {}; try { j = await r.json(); } catch (e) { /* not JSON */ }
          throw new Error(j.error || ("HTTP " + r.status));
        }
        const blob = await r.blob();
        const name = "nanoloop-" + daemon + "-" + id + ".h5";
        const a = document.createElement("a");
        a.href = URL.createObjectURL(blob);
        a.download = name;
        document.body.appendChild(a); a.click(); a.remove();
        setTimeout(() => URL.revokeObjectURL(a.href), 5000);
        text(st, "downloaded " + name + " (" + blob.size + " bytes)");
        stats.record = { state: "downloaded", id, name, bytes: blob.size };
        return;
      }
    } catch (e) {
      text(st, "record: " + (e && e.message ? e.message : e));
      stats.record = { state: "failed", error: String(e && e.message ? e.message : e) };
    }
  }

  // ---- status ---------------------------------------------------------------------------------
  function setLost(lost) {
    stats.lost = lost;
    $("lost").hidden = !lost;
    document.body.classList.toggle("is-lost", lost);
  }

  function onStatus(s) {
    if (!current || s.daemon !== current.daemon) return;
    stats.status_updates++;
    setLost(s.alive === false);
    text($("daemon-info"), s.daemon + " · " + s.rate_hz + " Hz · " + (s.realtime ? "real-time" : "not real-time"));
    for (const [p, k] of [["wl", "wake_latency"], ["ex", "exec_time"]]) {
      const l = s[k] || {};
      for (const q of ["min", "p50", "p99", "p999", "max"]) text($(p + "-" + q), fmtNs(l[q + "_ns"]));
    }
    text($("h-cycles"), s.cycles);
    text($("h-overruns"), s.overruns);
    text($("h-trips"), s.trips);
    text($("h-rejected"), s.commands_rejected);
    text($("h-tdropped"), s.telemetry_dropped);
    drawHistograms(s);
    for (const ax of s.axes || []) if (current.views[ax.name]) current.views[ax.name].status(ax);
  }

  // ---- loop health: the daemon's wake-latency and execution-time histograms ------------------
  // Status carries {count, bins: [[lo_ns, width_ns, count], ...]} (8 bins per octave, non-empty
  // only). Drawn as bars over a log time axis with a log count axis, at most once a second.
  let histGraphs = null, histLast = 0;
  function histPlotter(e, widths) {
    const ctx = e.drawingContext, g = e.dygraph, area = e.plotArea;
    ctx.fillStyle = e.color;
    const bottom = area.y + area.h;
    for (const p of e.points) {
      if (p.yval === null || !isFinite(p.canvasy)) continue;
      const x1 = g.toDomXCoord(p.xval + (widths[p.xval] || 0));
      ctx.fillRect(p.canvasx, p.canvasy, Math.max(1, x1 - p.canvasx), bottom - p.canvasy);
    }
  }
  function histRows(h) {
    // x: the bin's lower edge in µs (a 0 ns bin drawn from 0.5 ns: the axis is logarithmic)
    const rows = [], widths = {};
    let sum = 0;
    for (const [lo, width, count] of h.bins || []) {
      const x = Math.max(lo, 0.5) / 1e3;
      rows.push([x, count]);
      widths[x] = (width > 0 ? width : lo) / 1e3;  // the overflow bin: as wide as its edge
      sum += count;
    }
    return { rows, widths, sum };
  }
  function drawHistograms(s) {
    if (!s.wake_latency_histogram || !s.exec_time_histogram) return;
    const now = performance.now();
    if (histGraphs && now - histLast < 1000) return;
    histLast = now;
    const make = (id, label, color) => {
      const holder = { widths: {} };
      holder.graph = new Dygraph($(id), [[1, 1]], {
        labels: [label + " [µs]", "cycles"], xlabel: label + " [µs] (log)", ylabel: "cycles (log)",
        logscale: true, axes: { x: { logscale: true, drawGrid: false } }, plotter: (e) => histPlotter(e, holder.widths),
        colors: [color], legend: "never", drawPoints: false, animatedZooms: false,
      });
      return holder;
    };
    if (!histGraphs) histGraphs = {
      wake: make("hist-wake", "wake latency", "#1565c0"),
      exec: make("hist-exec", "execution time", "#6a1b9a"),
    };
    for (const [k, key] of [["wake", "wake_latency_histogram"], ["exec", "exec_time_histogram"]]) {
      const h = s[key], d = histRows(h);
      stats.histograms[k] = { count: h.count, bins: d.rows.length, sum: d.sum };
      if (d.rows.length === 0) continue;
      const x0 = d.rows[0][0], last = d.rows[d.rows.length - 1];
      histGraphs[k].widths = d.widths;
      histGraphs[k].graph.updateOptions({ file: d.rows,
                                          dateWindow: [x0 / 1.2, (last[0] + d.widths[last[0]]) * 1.2] });
    }
    stats.histograms.draws++;
    text($("hh-overruns"), s.overruns);
    text($("hh-tdropped"), s.telemetry_dropped);
  }

  // A tune, select or set-limits changed what an axis runs: reload its panel and design view.
  function onAxisInfo(m) {
    const v = current.views[m.axis];
    if (v && v.infoRevision !== m.revision) v.loadController();
  }

  function connectStatus() {
    const ws = new WebSocket(wsUrl("/ws/status"));
    current.statusWs = ws;
    const mine = current;
    ws.onopen = () => { stats.status_connected = true; };
    ws.onmessage = (ev) => {
      if (current !== mine) return;
      let m;
      try { m = JSON.parse(ev.data); } catch (e) { return; }
      if (m.type === "status") onStatus(m);
      else if (m.type === "lost" && m.daemon === current.daemon) setLost(true);
      else if (m.type === "axis_info" && m.daemon === current.daemon) onAxisInfo(m);
    };
    ws.onclose = () => {
      stats.status_connected = false;
      if (current === mine) setTimeout(() => { if (current === mine) connectStatus(); }, 1000);
    };
  }

  function connectTelemetry() {
    const mine = current;
    const ws = new WebSocket(wsUrl("/ws/telemetry?daemon=" + encodeURIComponent(current.daemon) + "&envelope=1"));
    ws.binaryType = "arraybuffer";
    current.ws = ws;
    ws.onopen = () => { stats.connected = true; $("conn").className = "conn ok"; text($("conn"), "connected"); };
    ws.onmessage = (ev) => {
      if (current !== mine) return;
      if (typeof ev.data === "string") {
        let m;
        try { m = JSON.parse(ev.data); } catch (e) { return; }
        if (m.type === "hello") hello(m);
        return;
      }
      decodeFrame(ev.data);
    };
    ws.onclose = () => {
      stats.connected = false;
      $("conn").className = "conn bad";
      text($("conn"), "telemetry disconnected");
      if (current === mine) setTimeout(() => { if (current === mine) connectTelemetry(); }, 1000);
    };
  }

  function hello(m) {
    // The axes of the telemetry: (re)build the views when they differ from what is shown.
    const axes = m.axes || [];
    current.rate_hz = m.rate_hz;
    current.decimate = m.decimate;
    if (current.ring && JSON.stringify(axes) === JSON.stringify(current.axes)) return;
    current.axes = axes;
    current.units = m.units || {};
    current.ring = new Ring(axes.length);
    $("axes").replaceChildren();
    current.views = {};
    axes.forEach((name, i) => { current.views[name] = new View(name, i, current.units[name]); });
  }

  function select(daemon) {
    if (current) {
      const old = current;
      current = null;
      if (old.ws) old.ws.close();
      if (old.statusWs) old.statusWs.close();
    }
    $("axes").replaceChildren();
    setLost(false);
    stats.daemon = daemon;
    current = { daemon, axes: [], units: {}, ring: null, views: {} };
    connectTelemetry();
    connectStatus();
  }

  async function loadSetups() {
    let res;
    try { res = await api("GET", "/api/setups"); } catch (e) { showError("cannot reach the gateway: " + e); return; }
    if (res.status !== 200) { showError("GET /api/setups: " + (res.body && res.body.error)); return; }
    const sel = $("setup");
    const have = sel.value;
    sel.replaceChildren();
    for (const s of res.body.setups || []) {
      const o = document.createElement("option");
      o.value = s.daemon;
      text(o, s.daemon + (s.alive === false ? " (LOST)" : "") + " · " + (s.axes || []).join(", "));
      sel.append(o);
    }
    if (have && [...sel.options].some((o) => o.value === have)) sel.value = have;
    if (!current && sel.value) select(sel.value);
    if (!sel.value) showError("no daemon on the gateway's domain yet");
    else showError("");
  }

  // ---- drawing: once per screen frame, when there is something new ------------------------------
  let fpsCount = 0, fpsSince = performance.now();
  function frame(now) {
    stats.rafs++;
    if (current && current.ring) {
      const r = current.ring;
      let newest = -1;
      const t0 = performance.now();
      for (const v of Object.values(current.views)) {
        const k = v.draw(r);
        if (k !== null && k >= 0) newest = k;
      }
      if (newest >= 0) {
        stats.draws++;
        stats.draw_ms_total += performance.now() - t0;
        fpsCount++;
        const d = { seq: r.seq[newest], due_ns: r.due[newest], t: r.t[newest], wall_ms: Date.now() };
        stats.last_drawn = d;
        stats.draw_log.push(d);
        if (stats.draw_log.length > 600) stats.draw_log.shift();
      }
      text($("h-samples"), stats.samples);
      text($("h-lost"), stats.samples_lost);
      text($("h-fdropped"), stats.frames_dropped);
    }
    if (now - fpsSince >= 1000) {
      stats.fps = fpsCount * 1000 / (now - fpsSince);
      fpsCount = 0; fpsSince = now;
      text($("h-fps"), stats.fps.toFixed(1));
    }
    requestAnimationFrame(frame);
  }

  window.nanoloopExportCsv = (axis) => (current && current.views[axis] ? current.views[axis].csv() : "");

  document.addEventListener("DOMContentLoaded", () => {
    $("setup").addEventListener("change", (e) => select(e.target.value));
    $("rec-start").addEventListener("click", recordH5);
    loadSetups();
    setInterval(loadSetups, 3000);
    requestAnimationFrame(frame);
  });
})();
