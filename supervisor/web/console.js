// The console: draws each state document (≤ 30 Hz) — the status table,
// the hand's joints against their limits and the tendon forces, the four
// tactile pads with their features, the arm, the world from above and
// from the side, and during a DIAL run its timeline. The e-stop buttons
// post to the server, which latches the stop as `dexctl stop` does.
"use strict";

(() => {
  const $ = id => document.getElementById(id);
  let meta = { joints: [], arm_joints: 6, fingers: Dex.FINGERS };
  let doc = null;
  let drawn = true;

  if (Dex.token) $("touchlink").href = Dex.withToken("/touch");
  Dex.api("GET", "/api/meta").then(m => { meta = m; }).catch(() => {});

  Dex.connect({
    onState: d => { doc = d; if (drawn) { drawn = false; requestAnimationFrame(draw); } },
    onStatus: s => { $("conn").textContent = s; },
  });

  function post(path) {
    $("estopmsg").textContent = "…";
    Dex.api("POST", path)
      .then(r => { $("estopmsg").textContent = r.message; $("estopmsg").className = "ok"; })
      .catch(e => { $("estopmsg").textContent = String(e.message || e); $("estopmsg").className = "bad"; });
  }
  $("estop").addEventListener("click", () => post("/api/estop"));
  $("clear").addEventListener("click", () => {
    if (confirm("Clear the emergency stop? The hand and arm may move again.")) post("/api/estop/clear");
  });

  const fmt = (v, d = 1) => (v == null || !isFinite(v) ? "–" : Number(v).toFixed(d));
  const esc = s => String(s).replace(/[&<>"]/g, c => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;" })[c]);

  function draw() {
    drawn = true;
    if (!doc) return;
    status(doc);
    hand(doc.hand);
    tactile(doc.tactile);
    arm(doc.arm);
    world(doc.world);
    timeline(doc.timeline);
  }

  function status(d) {
    const p = $("estopstate");
    p.textContent = d.estop ? "E-STOP LATCHED" : "e-stop clear";
    p.className = "pill " + (d.estop ? "latched" : "clear");
    const rows = (d.health || []).map(r => {
      const cls = r.state === "healthy" ? "ok" : r.state === "stale" || r.state === "faulted" ? "bad" : "warn";
      return `<tr><td>${esc(r.process)}</td><td>${r.pid ?? "–"}</td><td class="${cls}">${esc(r.state)}</td>` +
        `<td>${r.loop_rate_hz > 0 ? fmt(r.loop_rate_hz) : "–"}</td><td class="${r.faults ? "warn" : ""}">${r.faults}</td>` +
        `<td>${r.heartbeat_age_ms ?? "–"} ms</td><td>${r.restarts ?? "–"}</td>` +
        `<td class="${r.estop ? "bad" : ""}">${r.estop ? "yes" : "no"}</td><td class="note">${esc(r.note || "")}</td></tr>`;
    });
    $("status").tBodies[0].innerHTML = rows.join("");
  }

  // Joints: one bar per joint from lower to upper limit, the measured angle
  // as a bar, the desired one as a tick; tendons: flexor up, extensor down.
  function hand(h) {
    const { g, w, h: H } = Dex.fit($("hand"));
    g.clearRect(0, 0, w, H);
    if (!h) { g.fillStyle = "#8b949e"; g.fillText("no hand/state", 10, 20); return; }
    $("hand-meta").textContent = `cycle ${h.cycle} · ${fmt(h.timing && h.timing.rate_hz)} Hz · ${h.estop ? "e-stop" : "running"}`;
    const fingers = h.joint_rad.length;
    const colW = w / fingers;
    const names = ["abd", "MCP", "PIP", "DIP"];
    const maxForce = 60;
    for (let f = 0; f < fingers; f++) {
      const x0 = f * colW + 8;
      g.fillStyle = Dex.FINGER_COLORS[f];
      g.font = "bold 13px system-ui";
      g.fillText(Dex.FINGERS[f], x0, 14);
      for (let j = 0; j < h.joint_rad[f].length; j++) {
        const lim = meta.joints[meta.arm_joints + 4 * f + j] || {};
        const lo = lim.lower ?? -1.6, hi = lim.upper ?? 1.6;
        const y = 26 + j * 34, bw = colW - 70, bx = x0 + 34;
        const X = v => bx + Math.min(1, Math.max(0, (v - lo) / (hi - lo))) * bw;
        g.fillStyle = "#8b949e"; g.font = "11px system-ui"; g.fillText(names[j], x0, y + 12);
        g.fillStyle = "#2d333b"; g.fillRect(bx, y, bw, 14);
        const q = h.joint_rad[f][j];
        const near = Math.min(q - lo, hi - q) < 0.05 * (hi - lo);
        g.fillStyle = near ? "#f85149" : Dex.FINGER_COLORS[f];
        g.fillRect(Math.min(X(0), X(q)), y + 2, Math.abs(X(q) - X(0)) + 1, 10);
        g.fillStyle = "#fff"; g.fillRect(X(h.desired_rad[f][j]) - 1, y - 2, 2, 18);
        g.fillStyle = "#8b949e"; g.fillText(fmt(q * 180 / Math.PI, 0) + "°", bx + bw + 4, y + 12);
      }
      // Tendon forces.
      const ty = 26 + 4 * 34 + 10, th = H - ty - 18;
      g.fillStyle = "#8b949e"; g.font = "11px system-ui"; g.fillText("tendons N (flexor ▲ extensor ▼)", x0, ty - 2);
      const mid = ty + th / 2;
      g.fillStyle = "#2d333b"; g.fillRect(x0, mid, colW - 16, 1);
      for (let j = 0; j < 4; j++) {
        const bx = x0 + j * (colW - 16) / 4 + 4, bw = (colW - 16) / 4 - 8;
        const fl = h.flexor_n[f][j], ex = h.extensor_n[f][j];
        const s = v => Math.min(1, v / maxForce) * (th / 2 - 2);
        g.fillStyle = "#29a0d6"; g.fillRect(bx, mid - s(fl), bw, s(fl));
        g.fillStyle = "#d29922"; g.fillRect(bx, mid + 1, bw, s(ex));
        g.fillStyle = "#8b949e"; g.fillText(fmt(fl, 0) + "/" + fmt(ex, 0), bx, H - 4);
      }
    }
  }

  // The pads: heat map (16×16), centroid, principal axis, Hough lines.
  function tactile(t) {
    const host = $("pads");
    if (!host.children.length) {
      for (let f = 0; f < 4; f++) {
        host.insertAdjacentHTML("beforeend", `<figure><canvas class="pad" id="pad${f}" data-finger="${f}"></canvas><figcaption id="padcap${f}">${Dex.FINGERS[f]}</figcaption></figure>`);
      }
    }
    if (!t) { $("tactile-meta").textContent = "no tactile/scan"; return; }
    $("tactile-meta").textContent = `scan ${t.seq} · link ${t.link_up ? "up" : "DOWN"} · ${t.frames_dropped} frames dropped`;
    t.pads.forEach((p, f) => {
      const { g, w, h } = Dex.fit($("pad" + f));
      const n = p.image.length, cw = w / n, ch = h / n;
      let max = 1;
      for (const row of p.image) for (const v of row) if (v > max) max = v;
      for (let r = 0; r < n; r++) for (let c = 0; c < n; c++) {
        const v = p.image[r][c] / max;
        g.fillStyle = heat(v);
        g.fillRect(c * cw, r * ch, cw + 0.5, ch + 0.5);
      }
      // Taxel coordinates (x = column, y = row, origin at taxel (0,0)'s centre) to pixels.
      const X = x => (x + 0.5) * cw, Y = y => (y + 0.5) * ch;
      g.lineWidth = 2;
      for (let i = 0; i < p.n_lines; i++) {
        const l = p.lines[i];
        const c = Math.cos(l.theta_rad), s = Math.sin(l.theta_rad);
        const x0 = l.rho_taxel * c, y0 = l.rho_taxel * s, L = 2 * n;
        g.strokeStyle = "#00e5ff";
        g.beginPath(); g.moveTo(X(x0 - L * s), Y(y0 + L * c)); g.lineTo(X(x0 + L * s), Y(y0 - L * c)); g.stroke();
      }
      if (p.contact || p.area_taxels > 0) {
        const [cx, cy] = p.centroid_taxel, a = p.principal_axis_rad, L = 3 + 5 * p.eccentricity;
        g.strokeStyle = "#fff";
        g.beginPath(); g.moveTo(X(cx - L * Math.cos(a)), Y(cy - L * Math.sin(a))); g.lineTo(X(cx + L * Math.cos(a)), Y(cy + L * Math.sin(a))); g.stroke();
        g.fillStyle = "#fff"; g.beginPath(); g.arc(X(cx), Y(cy), 4, 0, 2 * Math.PI); g.fill();
      }
      $("padcap" + f).textContent = `${Dex.FINGERS[f]} · ${p.contact ? "contact" : "–"} · ${p.area_taxels} taxels · ${p.n_lines} lines`;
    });
  }

  function heat(v) {
    // black → red → yellow → white
    const r = Math.min(255, Math.round(765 * v)), g = Math.min(255, Math.max(0, Math.round(765 * v - 255))), b = Math.max(0, Math.round(765 * v - 510));
    return `rgb(${r},${g},${b})`;
  }

  function arm(a) {
    const t = $("arm");
    if (!a) { t.innerHTML = "<tr><td>no arm/state</td></tr>"; return; }
    const deg = r => fmt(r * 180 / Math.PI, 1);
    const rows = [
      ["wrist x y z (mm)", a.wrist_m.map(v => fmt(v * 1000, 1)).join("  ")],
      ["wrist O A T (°)", a.wrist_oat_rad.map(deg).join("  ")],
      ["joints (°)", a.joint_rad.map(deg).join("  ")],
      ["link", a.link_ok ? '<span class="ok">ok</span>' : '<span class="bad">DOWN</span>'],
      ["moving / program", `${a.moving ? "moving" : "idle"} · ${a.program_running ? esc(a.program || "running") : "no program"}`],
      ["path mode (ALTER)", a.alter_mode ? "on" : "off"],
      ["speed", fmt(a.speed_percent, 0) + " %"],
      ["last", esc(a.message || "")],
    ];
    t.innerHTML = rows.map(([k, v]) => `<tr><td>${k}</td><td>${v}</td></tr>`).join("");
  }

  // Objects as boxes of their size at their position (yaw from rpy for the
  // top view); the table top as a line in the side view.
  function world(wd) {
    const top = Dex.fit($("top")), side = Dex.fit($("side"));
    for (const v of [top, side]) v.g.clearRect(0, 0, v.w, v.h);
    if (!wd) { $("world-meta").textContent = "no emu/world"; return; }
    const objs = wd.objects.slice(0, wd.n_objects);
    $("world-meta").textContent = `${wd.world_file} · step ${wd.step} · ${fmt(wd.sim_time_s, 1)} s`;
    // Fixed extents that hold the PUMA's reach.
    const view = (v, xr, yr) => {
      const s = Math.min(v.w / (xr[1] - xr[0]), v.h / (yr[1] - yr[0]));
      return { X: x => (x - xr[0]) * s, Y: y => v.h - (y - yr[0]) * s, s };
    };
    const T = view(top, [-0.2, 1.0], [-0.6, 0.6]);
    const S = view(side, [-0.2, 1.0], [-0.1, 0.9]);
    const grid = (v, m) => {
      v.g.strokeStyle = "#2d333b"; v.g.lineWidth = 1;
      v.g.beginPath(); v.g.moveTo(m.X(0), 0); v.g.lineTo(m.X(0), v.h); v.g.stroke();
      v.g.fillStyle = "#8b949e"; v.g.fillRect(m.X(0) - 4, m.Y(0) - 4, 8, 8);
    };
    grid(top, T); grid(side, S);
    side.g.strokeStyle = "#8b949e"; side.g.lineWidth = 2;
    side.g.beginPath(); side.g.moveTo(0, S.Y(wd.table_top_m)); side.g.lineTo(side.w, S.Y(wd.table_top_m)); side.g.stroke();
    const colors = ["#e4572e", "#29a0d6", "#76b041", "#b86bd6", "#d29922", "#f778ba", "#56d4dd", "#a5d6ff"];
    const legend = [];
    objs.forEach((o, i) => {
      const c = colors[i % colors.length];
      const [x, y, z] = o.position_m, [sx, sy, sz] = o.size_m;
      const yaw = o.rpy_deg[2] * Math.PI / 180;
      top.g.save(); top.g.translate(T.X(x), T.Y(y)); top.g.rotate(-yaw);
      top.g.fillStyle = c + "88"; top.g.strokeStyle = c;
      top.g.fillRect(-sx * T.s / 2, -sy * T.s / 2, sx * T.s, sy * T.s); top.g.strokeRect(-sx * T.s / 2, -sy * T.s / 2, sx * T.s, sy * T.s);
      top.g.restore();
      side.g.fillStyle = c + "88"; side.g.strokeStyle = c;
      side.g.fillRect(S.X(x - sx / 2), S.Y(z + sz / 2), sx * S.s, sz * S.s); side.g.strokeRect(S.X(x - sx / 2), S.Y(z + sz / 2), sx * S.s, sz * S.s);
      const held = o.held_by ? " held" : "", onTable = o.on_table ? " on table" : "";
      legend.push(`<span style="color:${c}">■ ${esc(o.name)}</span> <span>(${esc(o.kind)}${held}${onTable})</span>`);
    });
    $("objects").innerHTML = legend.join(" ");
  }

  // The DIAL run (dial/timeline): events as bars on their ticks, the
  // current tick, stretched ticks, outcomes coloured, the failing event
  // highlighted.
  function timeline(tl) {
    const sec = $("timeline-s");
    if (!tl || !tl.events || !tl.events.length) { sec.hidden = true; return; }
    sec.hidden = false;
    $("tl-title").textContent = `${tl.script || ""} · tick ${tl.current_tick ?? "–"} of ${tl.ticks ?? "–"} · ${tl.state || ""}`;
    const { g, w, h } = Dex.fit($("timeline"));
    g.clearRect(0, 0, w, h);
    const ticks = Math.max(1, tl.ticks || 1);
    const lines = Math.max(1, ...tl.events.map(e => (e.line ?? 0) + 1));
    const left = 40, tw = (w - left - 8) / ticks, lh = Math.min(28, (h - 24) / lines);
    const stretched = new Set(tl.stretched_ticks || []);
    for (let t = 0; t < ticks; t++) {
      g.fillStyle = stretched.has(t) ? "rgba(210,153,34,0.25)" : t % 2 ? "#1b1f24" : "#22272e";
      g.fillRect(left + t * tw, 0, tw, h - 16);
      g.fillStyle = "#8b949e"; g.font = "10px system-ui"; g.fillText(String(t), left + t * tw + 2, h - 4);
    }
    const color = { reached: "#3fb950", contact: "#29a0d6", done: "#3fb950", running: "#d29922", pending: "#444c56", failed: "#f85149" };
    for (const e of tl.events) {
      const y = 4 + (e.line ?? 0) * lh;
      const x = left + e.start_tick * tw, bw = Math.max(4, (e.end_tick - e.start_tick + 1) * tw - 2);
      g.fillStyle = color[e.outcome] || "#6e7681";
      g.fillRect(x, y, bw, lh - 4);
      if (e.failed) { g.strokeStyle = "#fff"; g.lineWidth = 3; g.strokeRect(x, y, bw, lh - 4); }
      g.fillStyle = "#fff"; g.font = "11px system-ui";
      g.fillText(String(e.name || e.instr || ""), x + 3, y + lh / 2 + 2, bw - 4);
    }
    if (tl.current_tick != null) {
      const x = left + (tl.current_tick + (tl.tick_fraction || 0)) * tw;
      g.strokeStyle = "#ff7b72"; g.lineWidth = 2; g.beginPath(); g.moveTo(x, 0); g.lineTo(x, h - 16); g.stroke();
    }
    $("tl-legend").innerHTML = Object.entries(color).map(([k, c]) => `<span style="color:${c}">■ ${k}</span>`).join("") +
      '<span style="color:#d29922">▒ stretched tick</span><span>□ failing event</span>' + (tl.failure ? ` <span class="bad">${esc(tl.failure)}</span>` : "");
  }

  window.addEventListener("resize", () => { drawn = false; requestAnimationFrame(draw); });
})();
