// The console: draws each state document (≤ 30 Hz) — the status table,
// the hand's joints against their limits and the tendon forces, the four
// tactile pads with their features, the arm, the world from above and
// from the side, and during a DIAL run its timeline. The e-stop buttons
// post to the server, which latches the stop as `dexctl stop` does (the
// Esc key anywhere on the page latches too); a clear asks first, in a
// dialog, and only then posts its confirmation.
//
// It never shows more than it knows: without a fresh document (the
// socket closed, nothing for 2 s, or only documents that far behind
// the server, queued by a busy browser) a banner says so, every row shows
// stale with its age growing and the stop pill says unknown; the server
// says the same when the set itself is gone (`set.up`, `estop: null`).
"use strict";

(() => {
  const $ = id => document.getElementById(id);
  let meta = { joints: [], arm_joints: 6, fingers: Dex.FINGERS };
  let doc = null;
  let drawn = true;

  Dex.api("GET", "/api/meta").then(m => { meta = m; }).catch(() => {});

  const redraw = () => { if (drawn) { drawn = false; requestAnimationFrame(draw); } };
  const link = Dex.connect({
    // The stop, the banners and the table at once (not in an animation
    // frame, which a busy or hidden page may hold back); the drawings in
    // the next frame.
    onState: d => { doc = d; status(d); redraw(); },
    onStatus: s => { $("conn").textContent = s; redraw(); },
  });
  // While no fresh document comes, the ages and the banner still move.
  setInterval(() => { if (!link.fresh()) status(doc); }, 250);

  function post(call) {
    $("estopmsg").textContent = "…";
    call()
      .then(r => { $("estopmsg").textContent = r.message; $("estopmsg").className = "ok"; })
      .catch(e => { $("estopmsg").textContent = String(e.message || e); $("estopmsg").className = "bad"; });
  }
  $("estop").addEventListener("click", () => post(Dex.latch));
  // Esc latches from anywhere on the page (also while the clear dialog is
  // open: it closes, and the stop is latched).
  document.addEventListener("keydown", ev => {
    if (ev.key === "Escape" && !ev.repeat) { post(Dex.latch); }
  });
  const dlg = $("cleardlg");
  $("clear").addEventListener("click", () => { dlg.returnValue = ""; dlg.showModal(); });
  dlg.addEventListener("close", () => { if (dlg.returnValue === "clear") post(Dex.clearConfirmed); });

  const fmt = (v, d = 1) => (v == null || !isFinite(v) ? "–" : Number(v).toFixed(d));
  const esc = s => String(s).replace(/[&<>"]/g, c => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;" })[c]);

  function draw() {
    drawn = true;
    if (!doc) { status(doc); return; }
    hand(doc.hand);
    tactile(doc.tactile);
    arm(doc.arm);
    world(doc.world);
    timeline(doc.timeline);
  }

  const secs = ms => fmt(ms / 1000, ms < 10000 ? 1 : 0);
  function banner(id, text) {
    const b = $(id);
    b.hidden = !text;
    if (text && b.textContent !== text) b.textContent = text;
  }

  // The stop pill, the banners and the status table, as far as they are
  // known: `d` the newest document (null before the first).
  function status(d) {
    const fresh = link.fresh();
    const since = link.sinceDoc();
    // The panels are old news without a fresh document or without the set.
    document.body.classList.toggle("stale", !fresh || !d || !d.set || !d.set.up);
    const known = fresh && d && d.set && d.set.up && typeof d.estop === "boolean";
    const p = $("estopstate");
    p.textContent = !known ? "e-stop unknown" : d.estop ? "E-STOP LATCHED" : "e-stop clear";
    p.className = "pill " + (!known ? "unknown" : d.estop ? "latched" : "clear");
    banner("banner-link", fresh ? "" : since == null
      ? "No connection to the web server yet: nothing below is live, and the state of the stop is unknown."
      : `No up-to-date state from the web server for ${secs(since)} s: everything below is from then, and the state of the stop is unknown. Reconnecting…`);
    const setAge = d && d.set ? d.set.newest_beat_ms : null;
    banner("banner-set", !fresh || !d || d.set.up ? "" : setAge == null
      ? "No set is running under this prefix: no process of it has ever beaten here. The state of the stop is unknown."
      : `The set is gone: none of its processes has beaten for ${secs(setAge)} s. The state of the stop is unknown.`);
    banner("banner-estop", known && d.estop
      ? "EMERGENCY STOP LATCHED: the hand holds and the arm is stopped. Clear it with “clear…” (asks to confirm) or dexctl stop --clear."
      : "");
    if (!d) return;
    const extra = fresh ? 0 : Math.round(since || 0);
    const rows = (d.health || []).map(r => {
      // Without a fresh document every row is old news.
      const state = !fresh && r.state !== "gone" ? "stale" : r.state;
      const cls = state === "healthy" ? "ok" : state === "stale" || state === "faulted" || state === "gone" ? "bad" : "warn";
      const age = r.heartbeat_age_ms == null ? "–" : `${r.heartbeat_age_ms + extra} ms`;
      return `<tr data-process="${esc(r.process)}" data-state="${esc(state)}"><td>${esc(r.process)}</td><td>${r.pid ?? "–"}</td><td class="${cls}">${esc(state)}</td>` +
        `<td>${r.loop_rate_hz > 0 ? fmt(r.loop_rate_hz) : "–"}</td><td class="${r.faults ? "warn" : ""}">${r.faults}</td>` +
        `<td class="${state === "healthy" ? "" : "bad"}">${age}</td><td>${r.restarts ?? "–"}</td>` +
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

  // The DIAL run (dial/timeline, as the server's `timeline`): one row per
  // resource (a row splits into lanes where bars overlap), each event a bar
  // on its ticks coloured by its outcome, the failing one outlined, the
  // stretched ticks shaded with how long the clock stood, the cursor at the
  // current tick (standing at a tick's end while that tick waits). SVG, one
  // <rect class="ev"> per event with its name and outcome as data
  // attributes (the browser test reads them). Rebuilt only when the run
  // changes; the cursor moves with every document. A run that ended stays
  // until the next one begins ("hide" puts it away until then).
  const TL_COLORS = { pending: "#444c56", running: "#d29922", ok: "#3fb950", failed: "#f85149", aborted: "#db6d28", skipped: "#6e7681" };
  const SVG = "http://www.w3.org/2000/svg";
  let tlKey = "", tlHidden = null, tlGeom = null;
  $("tl-hide").addEventListener("click", () => { if (doc && doc.timeline) { tlHidden = doc.timeline.run; draw(); } });

  function timeline(tl) {
    const sec = $("timeline-s");
    if (!tl || tl.run === tlHidden) { sec.hidden = true; return; }
    sec.hidden = false;
    sec.dataset.state = tl.state;
    sec.dataset.script = tl.script;
    const ended = tl.ended ? ` · ended ${tl.state} ${fmt(tl.ended_ago_s, 0)} s ago` : ` · ${tl.state}`;
    const wait = tl.waiting_s > 0.05 ? ` · tick ${tl.current_tick} waiting ${fmt(tl.waiting_s, 1)} s` : "";
    const name = tl.script.slice(tl.script.lastIndexOf("/") + 1);
    $("tl-title").textContent = `${name} · tick ${tl.current_tick} of ${tl.ticks}${ended}${wait}`;
    $("tl-title").title = tl.script;
    $("tl-title").className = tl.state === "failed" || tl.state === "lost" ? "bad" : tl.state === "ok" ? "ok" : "";
    const svg = $("timeline");
    const width = Math.max(300, svg.getBoundingClientRect().width);
    const key = [tl.run, width, tl.ticks, JSON.stringify(tl.events), JSON.stringify(tl.stretches)].join("|");
    if (key !== tlKey) { tlKey = key; tlGeom = tlBuild(svg, tl, width); }
    // The cursor and the waiting tick, every document.
    const g = tlGeom, x = g.X(tl.tick_pos);
    const cur = $("tl-cursor");
    cur.setAttribute("x1", x); cur.setAttribute("x2", x);
    cur.style.display = tl.current_tick > 0 && !tl.ended ? "" : "none";
    const w = $("tl-wait");
    if (tl.waiting_s > 0.05 && !tl.ended) {
      w.setAttribute("x", g.X(tl.current_tick - 1)); w.setAttribute("width", g.tw); w.style.display = "";
    } else w.style.display = "none";
    const err = $("tl-error");
    // The error names the script as given; its directory only in the tooltip.
    const dir = tl.script.slice(0, tl.script.lastIndexOf("/") + 1);
    err.textContent = dir && tl.error.startsWith(dir) ? tl.error.slice(dir.length) : tl.error;
    err.title = tl.error;
    err.hidden = !tl.error;
    const extra = [];
    if (tl.stretch_count) extra.push(`${tl.stretch_count} stretched ticks, ${fmt(tl.stretched_s, 2)} s`);
    if (tl.dropped_events) extra.push(`${tl.dropped_events} occurrences not shown (table full)`);
    $("tl-extra").textContent = extra.join(" · ");
  }

  function tlBuild(svg, tl, width) {
    // Rows by resource in order of first use; lanes where bars overlap.
    // (The document's events stay as they are: a redraw of the same
    // document compares them.)
    const rows = [], byRes = new Map();
    const at = tl.events.map(e => {
      let r = byRes.get(e.res);
      if (!r) { r = { res: e.res, lanes: [] }; byRes.set(e.res, r); rows.push(r); }
      const end = e.start + Math.max(1, e.ticks) - 1;
      let lane = r.lanes.findIndex(l => l.end < e.start);
      if (lane < 0) { lane = r.lanes.length; r.lanes.push({ end: 0, prev: null }); }
      const l = r.lanes[lane], place = { lane, row: r, next: null };
      if (l.prev) l.prev.next = e.start;
      l.end = end; l.prev = place;
      return place;
    });
    const left = 110, right = 8, laneH = 22, top = 16, ruler = 18;
    let y = top;
    for (const r of rows) { r.y = y; y += Math.max(1, r.lanes.length) * laneH + 4; }
    const height = Math.max(y, top + laneH) + ruler;
    const ticks = Math.max(1, tl.ticks);
    const tw = (width - left - right) / ticks;
    const X = t => left + t * tw;
    const parts = [];
    const stretched = new Map((tl.stretches || []).map(([t, s]) => [t, s]));
    for (let t = 1; t <= ticks; t++) {
      const st = stretched.get(t);
      const fill = st != null ? "rgba(210,153,34,0.28)" : t % 2 ? "#1b1f24" : "#22272e";
      parts.push(`<rect class="${st != null ? "tick stretched" : "tick"}" data-tick="${t}" x="${X(t - 1)}" y="${top - 4}" width="${tw}" height="${height - top - ruler + 4}" fill="${fill}">` +
        (st != null ? `<title>tick ${t} stretched ${fmt(st, 3)} s</title>` : "") + "</rect>");
      if (st != null) parts.push(`<text class="stretch" x="${X(t - 0.5)}" y="${top - 6}" text-anchor="middle">+${fmt(st, 1)}s</text>`);
    }
    const every = tw >= 18 ? 1 : tw >= 7 ? 5 : 10;
    for (let t = 1; t <= ticks; t++) {
      if (t === 1 || t % every === 0) parts.push(`<text class="ruler" x="${X(t - 0.5)}" y="${height - 4}" text-anchor="middle">${t}</text>`);
    }
    for (const r of rows) parts.push(`<text class="res" x="4" y="${r.y + 15}">${esc(r.res)}</text>`);
    tl.events.forEach((e, i) => {
      const p = at[i];
      const bx = X(e.start - 1) + 1, bw = Math.max(3, Math.max(1, e.ticks) * tw - 2), by = p.row.y + p.lane * laneH;
      const c = TL_COLORS[e.outcome] || "#6e7681";
      const skipped = e.outcome === "skipped";
      const fill = skipped ? "none" : c, stroke = e.failing ? "#ffffff" : skipped ? c : "none";
      const sw = e.failing ? 3 : 1.5, dash = skipped ? ' stroke-dasharray="4 3"' : "";
      const endNote = e.end ? ` (${e.end})` : "";
      const last = e.start + Math.max(1, e.ticks) - 1;
      const tip = `${e.name} · ${e.instr} on ${e.res} · ticks ${e.start}–${last} · ${e.outcome}${endNote}${e.line ? " · line " + e.line : ""}${e.failing ? " · the run failed here" : ""}`;
      parts.push(`<rect class="ev${e.failing ? " failing" : ""}" data-name="${esc(e.name)}" data-outcome="${e.outcome}" data-start="${e.start}" data-ticks="${e.ticks}"${e.failing ? ' data-failing="1"' : ""}` +
        ` x="${bx}" y="${by}" width="${bw}" height="${laneH - 4}" rx="3" fill="${fill}" stroke="${stroke}" stroke-width="${sw}"${dash}><title>${esc(tip)}</title></rect>`);
      // The label in its bar, or on past a short bar up to the next one.
      const label = (e.failing ? "✖ " : "") + e.name + (e.end === "contact" ? " ⊣" : "");
      const room = X((p.next ?? ticks + 1) - 1) - bx - 2;
      const lw = Math.max(bw, Math.min(room, 7 * label.length + 8));
      parts.push(`<svg x="${bx}" y="${by}" width="${lw}" height="${laneH - 4}"><text class="evl" x="4" y="13">${esc(label)}</text></svg>`);
    });
    parts.push(`<rect id="tl-wait" y="${top - 4}" height="${height - top - ruler + 4}" fill="none" stroke="#d29922" stroke-width="2" stroke-dasharray="3 3" style="display:none"></rect>`);
    parts.push(`<line id="tl-cursor" y1="${top - 8}" y2="${height - ruler}" stroke="#ff7b72" stroke-width="2"></line>`);
    svg.setAttribute("viewBox", `0 0 ${width} ${height}`);
    svg.setAttribute("height", height);
    svg.innerHTML = parts.join("");
    return { X, tw };
  }

  window.addEventListener("resize", () => { drawn = false; requestAnimationFrame(draw); });
})();
