// WaveMan dashboard: one WebSocket of live messages, drawn on canvases. Plain JS, no build step,
// nothing loaded from the network. window.waveman exposes counters the browser tests read, and
// `labels` (canvas id -> the axis, tick and colour-bar labels drawn on it) and `boxes` (canvas id ->
// its plot area in canvas pixels).
"use strict";
(function () {
  const W = window.waveman = {
    stats: { frameUpdates: 0, framesReceived: 0, decisions: 0, messages: 0, connects: 0 },
    layout: null, frame: null, decision: null, record: null, robot: null, status: null, link: null,
    trail: [], labels: {}, boxes: {},
  };
  const P = window.WavePlot;
  const $ = (id) => document.getElementById(id);
  const deg = Math.PI / 180;
  let frameDirty = false, user = null;

  // ---------- colour maps ----------
  const V_SCALE_MPS = 1.5;  // point colours saturate at this radial speed
  function velocityColour(v) {  // approaching (v < 0) blue, receding red, still grey-white
    const t = Math.max(-1, Math.min(1, v / V_SCALE_MPS));
    const r = t > 0 ? 255 : Math.round(255 * (1 + t)), b = t < 0 ? 255 : Math.round(255 * (1 - t));
    const g = Math.round(255 * (1 - Math.abs(t)) * 0.9 + 40);
    return `rgb(${r},${g},${b})`;
  }

  // ---------- views ----------
  // One metre is the same number of pixels across and up; the plot box holds the metric extent.
  const M = { left: 42, right: 8, top: 8, bottom: 32, bar: 64 };
  function viewGeometry(canvas, kind) {
    const L = W.layout || { max_range_m: 6.4, fov_azimuth_deg: 55, fov_elevation_deg: 55 };
    const R = L.max_range_m, w = canvas.width, h = canvas.height;
    const aw = w - M.left - (kind === "top" ? M.bar : M.right), ah = h - M.top - M.bottom;
    const xa = kind === "top" ? Math.max(R * Math.sin(L.fov_azimuth_deg * deg), 2.5) : R;  // half width / width
    const span = kind === "top" ? 2 * xa : R, zmax = 2.5;
    const s = Math.min(aw / span, ah / (kind === "top" ? R : 2 * zmax));
    const box = { w: span * s, h: (kind === "top" ? R : 2 * zmax) * s };
    box.x = M.left + (aw - box.w) / 2; box.y = M.top + (ah - box.h) / 2;
    if (kind === "top") {
      return { R, L, s, box, ox: box.x + box.w / 2, oy: box.y + box.h, xa: { lo: -xa, hi: xa, title: "x (m)" },
               ya: { lo: 0, hi: R, title: "y (m)" }, X: (x) => box.x + (x + xa) * s, Y: (y) => box.y + box.h - y * s };
    }
    return { R, L, s, box, ox: box.x, oy: box.y + box.h / 2, xa: { lo: 0, hi: R, title: "y (m)" },
             ya: { lo: -zmax, hi: zmax, title: "z (m)" }, X: (y) => box.x + y * s, Y: (z) => box.y + box.h / 2 - z * s, zmax };
  }

  function drawBackground(ctx, g, kind) {
    const { R, L, s } = g;
    ctx.clearRect(0, 0, ctx.canvas.width, ctx.canvas.height);
    W.labels[ctx.canvas.id] = P.axes(ctx, g.box, g.xa, g.ya);
    W.boxes[ctx.canvas.id] = g.box;
    if (kind === "top") {  // the legend of the point colours
      const b = { x: ctx.canvas.width - M.bar + 8, y: g.box.y, w: 8, h: g.box.h };
      const ticks = P.ticks(-V_SCALE_MPS, V_SCALE_MPS, 7);
      P.colourBar(ctx, b, (q) => velocityColour((2 * q - 1) * V_SCALE_MPS),
                  ticks.values.map((v) => ({ q: (v + V_SCALE_MPS) / (2 * V_SCALE_MPS), text: P.fmt(v, ticks.step) })),
                  "radial velocity (m/s)", W.labels[ctx.canvas.id]);
    }
    const half = (kind === "top" ? L.fov_azimuth_deg : L.fov_elevation_deg) * deg;
    ctx.save();
    ctx.beginPath(); ctx.rect(g.box.x, g.box.y, g.box.w, g.box.h); ctx.clip();
    ctx.fillStyle = "rgba(63,191,127,0.07)"; ctx.strokeStyle = "rgba(63,191,127,0.5)";
    ctx.beginPath(); ctx.moveTo(g.ox, g.oy);
    // the field of view: the element's half-power beamwidth out to the maximum range
    const a0 = kind === "top" ? -Math.PI / 2 - half : -half, a1 = kind === "top" ? -Math.PI / 2 + half : half;
    ctx.arc(g.ox, g.oy, R * s, a0, a1); ctx.closePath(); ctx.fill(); ctx.stroke();
    ctx.strokeStyle = "rgba(255,255,255,0.08)"; ctx.fillStyle = "#56606d"; ctx.font = "10px sans-serif";
    for (let r = 1; r <= Math.floor(R); r++) {
      ctx.beginPath();
      if (kind === "top") ctx.arc(g.ox, g.oy, r * s, -Math.PI / 2 - half, -Math.PI / 2 + half);
      else ctx.arc(g.ox, g.oy, r * s, -half, half);
      ctx.stroke();
      if (kind === "top") ctx.fillText(`${r} m`, g.ox + 3, g.oy - r * s + 10);
      else ctx.fillText(`${r} m`, g.ox + r * s - 8, g.oy + 12);
    }
    if (kind === "side" && L.height_m) {  // floor, when the mounting height is known
      ctx.strokeStyle = "#4a4030"; ctx.beginPath(); ctx.moveTo(g.box.x, g.Y(-L.height_m)); ctx.lineTo(g.box.x + g.box.w, g.Y(-L.height_m)); ctx.stroke();
    }
    // side-view labels staggered by ground distance: P2, P1 and P4 lie within 0.3 m of each other
    const rank = new Map([...(L.positions || [])].sort((a, b) => a.y - b.y).map((p, k) => [p.name, k]));
    for (const p of L.positions || []) {
      const px = kind === "top" ? g.X(p.x) : g.X(p.y);
      ctx.strokeStyle = "#d9b45a"; ctx.fillStyle = "#d9b45a"; ctx.font = "11px sans-serif";
      if (kind === "top") {
        ctx.beginPath(); ctx.arc(px, g.Y(p.y), 6, 0, 2 * Math.PI); ctx.stroke();
        ctx.fillText(p.name + (p.posture === "seated" ? " (s)" : ""), px + 8, g.Y(p.y) + 4);
      } else {
        ctx.beginPath(); ctx.moveTo(px, g.oy - 4); ctx.lineTo(px, g.oy + 4); ctx.stroke();
        ctx.fillText(p.name, px - 7, g.oy + 22 + (rank.get(p.name) % 3) * 11);
      }
    }
    ctx.restore();
    ctx.fillStyle = "#3fbf7f"; ctx.fillRect(g.ox - 5, g.oy - 3, 10, 6);  // the radar, on the box's edge
  }

  function drawFrame(ctx, g, f, kind, alpha) {
    const n = f.n, H = kind === "top" ? f.x : f.y, V = kind === "top" ? f.y : f.z;
    ctx.globalAlpha = alpha;
    for (let i = 0; i < n; i++) {
      ctx.fillStyle = velocityColour(f.v[i]);
      const r = 1.5 + Math.max(0, Math.min(3, (f.snr[i] || 0) / 10));
      ctx.beginPath(); ctx.arc(g.X(H[i]), g.Y(V[i]), r, 0, 2 * Math.PI); ctx.fill();
    }
    ctx.globalAlpha = 1;
  }
  // The current frame, and behind it the last `trail_frames` frames, fading with their age in frames.
  function drawPoints(ctx, g, f, kind) {
    if (!f) return;
    ctx.save();
    ctx.beginPath(); ctx.rect(g.box.x, g.box.y, g.box.w, g.box.h); ctx.clip();
    const N = trailFrames();
    for (const old of W.trail) {
      const age = f.i - old.i;
      if (age >= 1 && age <= N) drawFrame(ctx, g, old, kind, 0.6 * (1 - age / (N + 1)));
    }
    drawFrame(ctx, g, f, kind, 1);
    ctx.restore();
    if (user) {  // the estimated user position (alignment's estimate of the last gesture)
      const ux = kind === "top" ? user.x : user.y, uy = kind === "top" ? user.y : user.z;
      if (Number.isFinite(ux) && Number.isFinite(uy)) {
        ctx.strokeStyle = "#ff5db1"; ctx.lineWidth = 2;
        ctx.beginPath(); ctx.moveTo(g.X(ux) - 8, g.Y(uy)); ctx.lineTo(g.X(ux) + 8, g.Y(uy));
        ctx.moveTo(g.X(ux), g.Y(uy) - 8); ctx.lineTo(g.X(ux), g.Y(uy) + 8); ctx.stroke(); ctx.lineWidth = 1;
      }
    }
  }

  const trailFrames = () => (W.layout && Number.isInteger(W.layout.trail_frames) ? W.layout.trail_frames : 8);
  function onFrame(m) {
    W.frame = m; W.stats.framesReceived++; frameDirty = true;
    // keep the frames within trail_frames of the newest (a restarted source starts a new trail)
    W.trail = W.trail.filter((f) => f.i < m.i && m.i - f.i <= trailFrames());
    W.trail.push(m);
  }

  // ---------- range-Doppler ----------
  const RD_M = { left: 44, right: 64, top: 8, bottom: 32 };
  function drawRangeDoppler(f) {
    const c = $("rd"), ctx = P.fit(c), L = W.layout, rd = f && f.rd;
    if (!L || !L.range_doppler) return;
    const cfg = L.range_doppler, R = cfg.range_bins, D = cfg.velocity_bins;
    const box = { x: RD_M.left, y: RD_M.top, w: c.width - RD_M.left - RD_M.right, h: c.height - RD_M.top - RD_M.bottom };
    let cells = null;
    if (rd && rd.b64) {
      const bin = atob(rd.b64);
      if (bin.length === R * D) { cells = new Uint8Array(R * D); for (let k = 0; k < bin.length; k++) cells[k] = bin.charCodeAt(k); }
    }
    if (cells) P.heat(ctx, box, R, D, (r, d) => cells[r * D + d]);
    else { ctx.fillStyle = `rgb(${P.LUT[0]},${P.LUT[1]},${P.LUT[2]})`; ctx.fillRect(box.x, box.y, box.w, box.h); }
    const labels = W.labels.rd = P.axes(ctx, box, { lo: -cfg.max_velocity_mps, hi: cfg.max_velocity_mps, title: "Doppler velocity (m/s)", grid: true },
                                        { lo: 0, hi: cfg.max_range_m, title: "range (m)", grid: true });
    W.boxes.rd = box;
    // log colour scale: q = log(1 + count) / log(1 + peak); ticks at 1, 3, 10, 30... below the peak
    const peak = rd ? rd.peak : 0, lp = Math.log1p(peak || 1), ticks = [{ q: 0, text: "0" }];
    for (const v of [1, 3, 10, 30, 100, 300, 1000, 3000]) if (v < 0.7 * peak) ticks.push({ q: Math.log1p(v) / lp, text: String(v) });
    if (peak > 0) ticks.push({ q: 1, text: peak >= 10 ? peak.toFixed(0) : peak.toFixed(1) });
    P.colourBar(ctx, { x: box.x + box.w + 8, y: box.y, w: 8, h: box.h }, P.viridis, ticks, "points per cell", labels);
    $("rd-note").textContent = rd && rd.outside ? `${rd.outside} points of this frame outside the axes` : "";
  }

  const top = $("topdown"), side = $("side");
  function render() {
    if (frameDirty) {
      frameDirty = false;
      const f = W.frame;
      for (const [c, kind] of [[top, "top"], [side, "side"]]) {
        const ctx = c.getContext("2d"), g = viewGeometry(c, kind);
        drawBackground(ctx, g, kind); drawPoints(ctx, g, f, kind);
      }
      W.drawn = f ? f.i : null; W.drawnTrail = W.trail.slice();  // what the views now show
      drawRangeDoppler(f);
      if (f) {
        $("frame-index").textContent = f.i; $("frame-points").textContent = f.n;
        $("src-fps").textContent = f.fps ? f.fps.toFixed(1) : "-";
        const s = $("seg-state"); s.textContent = f.active ? "gesture" : "idle"; s.className = "badge " + (f.active ? "on" : "off");
        W.stats.frameUpdates++;
      }
    }
    requestAnimationFrame(render);
  }
  requestAnimationFrame(render);

  let lastCount = 0, lastT = performance.now();
  setInterval(() => {
    const now = performance.now(), n = W.stats.frameUpdates;
    W.stats.pageFps = (n - lastCount) / ((now - lastT) / 1000);
    $("page-fps").textContent = W.stats.pageFps.toFixed(1);
    lastCount = n; lastT = now;
  }, 1000);

  // ---------- decision, spectrograms ----------
  function fmtUser(u) {
    if (!u || ![u.range_m, u.azimuth_deg, u.elevation_deg].every(Number.isFinite)) return "not located yet";
    return `${u.range_m.toFixed(2)} m, az ${u.azimuth_deg.toFixed(1)}\u00b0, el ${u.elevation_deg.toFixed(1)}\u00b0`;
  }
  // One channel of a segment's spectrogram: bins (low at the bottom) over time, with axes and a colour bar.
  const SPEC_M = { left: 44, right: 58, top: 6, bottom: 32 };
  function heat(canvas, spec, kind, c) {
    const ctx = P.fit(canvas), m = spec && spec[kind], map = m ? m.data[c] : null;
    delete W.labels[canvas.id];
    if (!map || !map.length || !map[0].length) return;
    const H = map.length, T = map[0].length, ax = spec.axes ? spec.axes[c] : null;
    const box = { x: SPEC_M.left, y: SPEC_M.top, w: canvas.width - SPEC_M.left - SPEC_M.right, h: canvas.height - SPEC_M.top - SPEC_M.bottom };
    P.heat(ctx, box, H, T, (r, t) => map[r][t]);
    const dur = m.duration_s;
    const xa = dur > 0 ? { lo: 0, hi: dur, title: "time (s)", most: 5 } : { lo: 0, hi: T, title: "time step", most: 5 };
    const ya = ax ? { lo: ax.lo, hi: ax.hi, title: `${ax.quantity} (${ax.unit})`, most: 5 } : { lo: 0, hi: H, title: "bin", most: 5 };
    const labels = W.labels[canvas.id] = P.axes(ctx, box, xa, ya);
    W.boxes[canvas.id] = box;
    const [lo, hi] = m.range[c];
    P.colourBar(ctx, { x: box.x + box.w + 6, y: box.y, w: 8, h: box.h }, P.viridis, hi > lo ? P.linearBarTicks(lo, hi) : [{ q: 0, text: P.fmt(lo, 1) }],
                "weight", labels);
  }
  function onDecision(d) {
    W.decision = d; W.stats.decisions++;
    const el = $("decision-label");
    el.textContent = d.label; el.className = "big" + (d.label === "none" ? " none" : "");
    $("decision-bar").style.width = `${Math.round(100 * (d.confidence || 0))}%`;
    const pct = `${(100 * (d.confidence || 0)).toFixed(1)}%`;
    $("decision-confidence").textContent = d.label !== "none" ? `confidence ${pct}` + (d.sent && d.seq != null ? ` \u00b7 sent #${d.seq}` : "")
      : (d.predicted && d.predicted !== "none" ? `rejected ${d.predicted} (${pct})` : `none (${pct})`);
    $("decision-latency").textContent = d.latency_ms != null ? `${d.latency_ms.toFixed(1)} ms` : "-";
    $("decision-reason").textContent = d.reason || "";
    const ol = $("history"); ol.textContent = "";
    for (const h of d.history || []) {
      const li = document.createElement("li");
      const what = h.label !== "none" ? h.label : `none (${h.predicted && h.predicted !== "none" ? h.predicted + ": " : ""}${h.reason})`;
      li.textContent = `${what} ${(100 * (h.confidence || 0)).toFixed(0)}% \u00b7 ${h.latency_ms != null ? h.latency_ms.toFixed(1) : "-"} ms \u00b7 t=${h.t != null ? h.t.toFixed(1) : "-"} s`;
      if (h.label === "none") li.className = "muted";
      ol.appendChild(li);
    }
    if (d.user) { user = d.user; $("user-pos").textContent = fmtUser(d.user); frameDirty = true; }
    const spec = d.spec;
    for (let c = 0; c < 3; c++) {
      $(`spec-ch-${c}`).textContent = spec && spec.channels[c] ? spec.channels[c] : "-";
      heat($(`spec-raw-${c}`), spec, "raw", c);
      heat($(`spec-aligned-${c}`), spec, "aligned", c);
    }
  }

  // ---------- robot ----------
  function pick(o, names) { for (const n of names) if (o && o[n] !== undefined && o[n] !== null) return o[n]; return undefined; }
  function onRobot(m) {
    W.robot = m;
    $("robot-off").hidden = true; $("robot-on").hidden = false;
    if (!m.ok) { $("robot-action").textContent = "unreachable"; $("robot-last").textContent = m.error || ""; return; }
    const s = m.state || {}, pose = s.pose || s;
    const x = pick(pose, ["x", "x_m"]), y = pick(pose, ["y", "y_m"]);
    const hd = pick(pose, ["heading_deg", "heading", "yaw_deg"]);
    $("robot-action").textContent = pick(s, ["action", "current_action", "behaviour"]) || "idle";
    $("robot-pose").textContent = x !== undefined ? `x ${(+x).toFixed(2)} m, y ${(+y).toFixed(2)} m` : "-";
    $("robot-heading").textContent = hd !== undefined ? `${(+hd).toFixed(0)}\u00b0` : "-";
    const last = pick(s, ["last_gesture", "gesture", "last"]);
    $("robot-last").textContent = last !== undefined ? (typeof last === "object" ? JSON.stringify(last) : String(last)) : "-";
    const c = $("robot-map"), ctx = c.getContext("2d"), sc = 20;
    ctx.clearRect(0, 0, c.width, c.height);
    ctx.strokeStyle = "rgba(255,255,255,0.08)";
    for (let k = -5; k <= 5; k++) {
      ctx.beginPath(); ctx.moveTo(c.width / 2 + k * sc, 0); ctx.lineTo(c.width / 2 + k * sc, c.height);
      ctx.moveTo(0, c.height / 2 + k * sc); ctx.lineTo(c.width, c.height / 2 + k * sc); ctx.stroke();
    }
    if (x !== undefined) {
      const px = c.width / 2 + x * sc, py = c.height / 2 - y * sc, a = (hd || 0) * deg;
      ctx.fillStyle = "#6cb4ff"; ctx.beginPath(); ctx.arc(px, py, 7, 0, 2 * Math.PI); ctx.fill();
      ctx.strokeStyle = "#6cb4ff"; ctx.lineWidth = 2; ctx.beginPath(); ctx.moveTo(px, py);
      // heading: counter-clockwise from +y (the sim robot starts facing +y, up on the map)
      ctx.lineTo(px - 18 * Math.sin(a), py - 18 * Math.cos(a)); ctx.stroke(); ctx.lineWidth = 1;
    }
  }

  // ---------- links ----------
  function badge(el, text, state, title) {
    el.textContent = text; el.title = title || "";
    el.className = "badge " + (state === "up" ? "on" : state === "down" ? "bad" : "off");
  }
  function onLink(m) {
    W.link = m;
    const r = m.radar || {}, parts = [];
    if (Number.isInteger(r.lost_frames)) parts.push(`lost ${r.lost_frames} frame${r.lost_frames === 1 ? "" : "s"}`);
    if (r.reconnects) parts.push(`${r.reconnects} reconnect${r.reconnects === 1 ? "" : "s"}`);
    badge($("link-radar"), `radar: ${r.state}` + (parts.length ? ` (${parts.join(", ")})` : "") + (r.state !== "up" && r.detail ? ` \u00b7 ${r.detail}` : ""),
          r.state, r.detail);
    const b = m.robot || {};
    let text = `robot: ${b.state}`;
    if (b.state === "up") text += ` (${b.age_s.toFixed(1)} s)`;
    else if (b.state === "down") text += b.age_s == null ? " (never answered)" : ` (last answer ${b.age_s.toFixed(1)} s ago)`;
    else if (b.state === "unknown") text = "robot: UDP only, no state";
    badge($("link-robot"), text, b.state, b.error || b.detail);
  }

  // ---------- record ----------
  function onRecord(r) {
    W.record = r;
    const p = $("record-prompt");
    p.textContent = r.state === "idle" ? "not recording" : r.prompt; p.className = "prompt " + r.state;
    $("record-take").textContent = r.take ? `${r.take.frames} frames, ${r.take.points} points, ${r.take.duration_s.toFixed(2)} s` + (r.take.user ? `, user ${fmtUser(r.take.user)}` : "") : "";
    $("record-progress").textContent = r.state === "idle" ? "" : `${r.saved}/${r.total} saved to ${r.out}` + (r.missed ? ` \u00b7 ${r.missed} missed` : "") + (r.message ? ` \u00b7 ${r.message}` : "");
    const running = !["idle", "done", "stopped", "error"].includes(r.state);
    $("record-accept").disabled = r.state !== "review"; $("record-redo").disabled = r.state !== "review";
    $("record-stop").disabled = !running; $("record-start").disabled = running;
    $("record-error").textContent = r.error || "";
  }
  async function post(path, body) {
    try {
      const res = await fetch(path, { method: "POST", headers: { "Content-Type": "application/json" }, body: body ? JSON.stringify(body) : "{}" });
      const data = await res.json();
      if (!res.ok) { $("record-error").textContent = data.detail || res.statusText; return null; }
      $("record-error").textContent = ""; onRecord(data); return data;
    } catch (e) { $("record-error").textContent = String(e); return null; }
  }
  $("record-form").addEventListener("submit", (ev) => {
    ev.preventDefault();
    const fd = new FormData(ev.target), body = {};
    for (const [k, v] of fd.entries()) body[k] = v;
    body.repetitions = parseInt(body.repetitions, 10);
    body.countdown_s = parseFloat(body.countdown_s);
    post("/api/record/start", body);
  });
  $("record-accept").addEventListener("click", () => post("/api/record/accept"));
  $("record-redo").addEventListener("click", () => post("/api/record/redo"));
  $("record-stop").addEventListener("click", () => post("/api/record/stop"));

  // ---------- the socket ----------
  function onStatus(s) {
    W.status = s;
    if (s.title) $("title").textContent = s.title;
    if (s.source_ended) { const c = $("conn"); c.textContent = s.source_error ? "source failed" : "source ended"; c.className = "badge " + (s.source_error ? "bad" : "off"); c.title = s.source_error || ""; }
  }
  const handlers = {
    frame: onFrame, decision: onDecision, robot: onRobot, record: onRecord, status: onStatus, link: onLink,
  };
  function connect() {
    const ws = new WebSocket(`${location.protocol === "https:" ? "wss" : "ws"}://${location.host}/ws`);
    ws.onopen = () => { W.stats.connects++; const c = $("conn"); c.textContent = "live"; c.className = "badge on"; };
    ws.onmessage = (ev) => {
      W.stats.messages++;
      const m = JSON.parse(ev.data), h = handlers[m.type];
      if (h) h(m);
    };
    ws.onclose = () => { const c = $("conn"); if (c.textContent === "live" || c.textContent === "connecting") { c.textContent = "reconnecting"; c.className = "badge off"; } setTimeout(connect, 1000); };
    ws.onerror = () => {};  // onclose follows and reconnects
    W.socket = ws;
  }
  fetch("/api/layout").then((r) => r.json()).then((l) => {
    W.layout = l; frameDirty = true;
    $("trail-frames").textContent = l.trail_frames;
    if (l.range_doppler) $("rd-half-life").textContent = l.range_doppler.half_life_s;
  }).catch(() => {}).finally(connect);
})();
