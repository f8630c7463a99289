// The touch page: every pointer on the surface is a TUIO cursor. 50 times
// a second (and at once when a touch starts, moves or ends) the page sends
// one TUIO 1.1 frame — source, alive, set per cursor, fseq — as a binary
// OSC packet on the WebSocket; the server forwards it unchanged to the
// mapper's TUIO address. The device's attitude goes with each frame as
// /dexctl/accel (gravity in g, device axes) from DeviceOrientation where
// the browser offers it; elsewhere the height slider stands in for a tilt
// (up raises, down lowers; it springs back to level on release).
// What the mapper made of it (registered fingers, scrolling, height, the
// hold) comes back in the state documents (teleop). Without a fresh
// document (the socket closed, or nothing for 2 s) the page says it is
// not connected instead of showing the last hold and finger names.
// The E-STOP button (top right, above everything) latches the stop with
// one tap, on the pointer going down.
"use strict";

(() => {
  const canvas = document.getElementById("surface");
  const $ = id => document.getElementById(id);
  const FRAME_MS = 20;

  // A source name of this browser, kept across reloads (the mapper keeps
  // a frame counter per source and a bounded number of sources).
  let sourceId;
  try {
    sourceId = localStorage.getItem("dex-tuio-source");
    if (!sourceId) {
      sourceId = Math.random().toString(36).slice(2, 10);
      localStorage.setItem("dex-tuio-source", sourceId);
    }
  } catch (_) { sourceId = Math.random().toString(36).slice(2, 10); }
  const source = "dexctl-web-" + sourceId + "@" + location.hostname;

  const cursors = new Map(); // pointerId -> {id, x, y, vx, vy, a, t}
  let nextSession = 1;
  let fseq = 0;
  let gravity = null;       // [fx, fy, fz] in g, from the device
  let tiltSource = "none";
  let sliderPitch = 0;
  let teleop = null;        // the mapper's state, from the documents
  let dirty = false;

  let stop = null;          // the document's estop: true, false, null (unknown)
  const link = Dex.connect({
    onState: doc => { teleop = doc.teleop || null; stop = doc.estop ?? null; render(); },
    onStatus: s => { $("conn").textContent = s; },
  });

  // One tap: the pointer going down latches (the page's touch handlers
  // keep the browser from making a click of a touch); a click (keyboard,
  // mouse) too, once.
  let lastStop = -1e9;
  function estop(ev) {
    ev.preventDefault();
    ev.stopPropagation();
    const now = performance.now();
    if (now - lastStop < 600) return;
    lastStop = now;
    const m = $("estopmsg");
    m.textContent = "E-STOP: sending…";
    m.className = "";
    Dex.latch()
      .then(r => { m.textContent = "E-STOP: " + r.message; m.className = "bad"; })
      .catch(e => { m.textContent = "E-STOP NOT SENT: " + String(e.message || e); m.className = "bad"; });
  }
  $("estop").addEventListener("pointerdown", estop);
  $("estop").addEventListener("click", estop);

  function norm(ev) {
    const r = canvas.getBoundingClientRect();
    const clamp = v => Math.min(1, Math.max(0, v));
    return [clamp((ev.clientX - r.left) / r.width), clamp((ev.clientY - r.top) / r.height)];
  }

  function down(ev) {
    ev.preventDefault();
    try { canvas.setPointerCapture(ev.pointerId); } catch (_) { /* synthetic pointers */ }
    const [x, y] = norm(ev);
    cursors.set(ev.pointerId, { id: nextSession++, x, y, vx: 0, vy: 0, a: 0, t: performance.now() });
    sendFrame();
  }

  function move(ev) {
    const c = cursors.get(ev.pointerId);
    if (!c) return;
    ev.preventDefault();
    const [x, y] = norm(ev);
    const now = performance.now();
    const dt = Math.max(1e-3, (now - c.t) / 1000);
    const vx = (x - c.x) / dt, vy = (y - c.y) / dt;
    c.a = (Math.hypot(vx, vy) - Math.hypot(c.vx, c.vy)) / dt;
    Object.assign(c, { x, y, vx, vy, t: now });
    dirty = true;
  }

  function up(ev) {
    if (!cursors.delete(ev.pointerId)) return;
    ev.preventDefault();
    sendFrame();
  }

  canvas.addEventListener("pointerdown", down);
  canvas.addEventListener("pointermove", move);
  canvas.addEventListener("pointerup", up);
  canvas.addEventListener("pointercancel", up);
  // No scrolling, zooming or context menus from the surface.
  for (const t of ["touchstart", "touchmove", "gesturestart", "contextmenu"]) {
    document.addEventListener(t, e => e.preventDefault(), { passive: false });
  }

  function currentGravity() {
    if (gravity) return gravity;
    // The slider as a tilt of the top edge (TUIO's /dexctl/accel convention).
    const a = sliderPitch * Math.PI / 180;
    return [0, -Math.sin(a), -Math.cos(a)];
  }

  function sendFrame() {
    fseq += 1;
    const list = [...cursors.values()];
    link.send(OSC.tuioFrame(source, list, fseq, currentGravity()));
    dirty = false;
    render();
  }

  setInterval(sendFrame, FRAME_MS);
  canvas.addEventListener("pointermove", () => { if (dirty) requestAnimationFrame(() => dirty && sendFrame()); });

  // Attitude: deviceorientation's beta (top edge raised) and gamma (roll)
  // give gravity in device axes: (sin γ cos β, −sin β, −cos γ cos β).
  function onOrientation(ev) {
    if (ev.beta == null || ev.gamma == null) return;
    const b = ev.beta * Math.PI / 180, g = ev.gamma * Math.PI / 180;
    gravity = [Math.sin(g) * Math.cos(b), -Math.sin(b), -Math.cos(g) * Math.cos(b)];
    if (tiltSource !== "device") { tiltSource = "device"; $("heightctl").classList.add("tilt"); }
  }
  function listenOrientation() { window.addEventListener("deviceorientation", onOrientation); }
  if (typeof DeviceOrientationEvent !== "undefined" && typeof DeviceOrientationEvent.requestPermission === "function") {
    // iOS asks the user first, from a gesture.
    const b = $("tiltbtn");
    b.hidden = false;
    b.addEventListener("click", () => {
      DeviceOrientationEvent.requestPermission().then(r => { if (r === "granted") { listenOrientation(); b.hidden = true; } });
    });
  } else if (typeof DeviceOrientationEvent !== "undefined") {
    listenOrientation();
  }

  const slider = $("slider");
  slider.addEventListener("input", () => { sliderPitch = Number(slider.value); });
  const release = () => { slider.value = "0"; sliderPitch = 0; };
  slider.addEventListener("pointerup", release);
  slider.addEventListener("pointercancel", release);
  slider.addEventListener("change", release);

  // The mapper's registered fingers by session: [{session, finger}] when
  // teleop/state names them.
  function fingerOf(session) {
    const fs = link.fresh() && teleop && teleop.fingers;
    if (!Array.isArray(fs)) return -1;
    const f = fs.find(f => f && f.session === session);
    return f ? f.finger : -1;
  }

  function render() {
    const { g, w, h } = Dex.fit(canvas);
    g.clearRect(0, 0, w, h);
    // Edge-scroll margins: lit while the mapper scrolls that way.
    const m = (teleop && teleop.margin) || 0.05;
    const scroll = (teleop && teleop.scroll) || [0, 0];
    const band = (x, y, bw, bh, on) => {
      g.fillStyle = on ? "rgba(255,196,0,0.55)" : "rgba(255,255,255,0.06)";
      g.fillRect(x, y, bw, bh);
    };
    band(0, 0, w * m, h, scroll[0] < 0);
    band(w * (1 - m), 0, w * m, h, scroll[0] > 0);
    band(0, 0, w, h * m, scroll[1] < 0);
    band(0, h * (1 - m), w, h * m, scroll[1] > 0);
    for (const c of cursors.values()) {
      const f = fingerOf(c.id);
      const color = f >= 0 ? Dex.FINGER_COLORS[f] : "#cccccc";
      g.beginPath();
      g.arc(c.x * w, c.y * h, 38, 0, 2 * Math.PI);
      g.fillStyle = color + "55";
      g.fill();
      g.lineWidth = 3;
      g.strokeStyle = color;
      g.stroke();
      g.fillStyle = "#fff";
      g.font = "16px system-ui, sans-serif";
      g.textAlign = "center";
      g.fillText(f >= 0 ? Dex.FINGERS[f] : "#" + c.id, c.x * w, c.y * h - 46);
    }
    const n = cursors.size;
    const fresh = link.fresh();
    $("offline").hidden = fresh;
    const touches = n + (n === 1 ? " touch" : " touches");
    const ss = $("stopstate");
    ss.textContent = !fresh || stop === null ? "stop unknown" : stop ? "STOP LATCHED" : "stop clear";
    ss.className = fresh && stop === false ? "ok" : "bad";
    // The fingers the mapper registered, named as it named them.
    const named = [...cursors.values()].map(c => fingerOf(c.id)).filter(f => f >= 0).sort().map(f => Dex.FINGERS[f]);
    if (!fresh) {
      $("conn").textContent = link.open() ? "no up-to-date state from the server" : "disconnected: retrying";
      $("fingers").textContent = n ? touches + ", unconfirmed: no connection" : "no connection";
      $("height").textContent = "height –";
      $("hold").textContent = "not connected to the server";
      $("hold").className = "bad";
    } else {
      $("conn").textContent = "connected";
      $("fingers").textContent = n
        ? touches + (named.length ? ": " + named.join(", ") : "")
        : "no touches: thumb first";
      if (teleop) {
        $("height").textContent = teleop.height_m != null ? "height " + (teleop.height_m * 1000).toFixed(0) + " mm" : "height –";
        $("hold").textContent = teleop.hold ? "HOLD: " + teleop.hold : "moving";
        $("hold").className = teleop.hold ? "bad" : "ok";
      } else {
        $("height").textContent = "height –";
        $("hold").textContent = "no mapper state";
        $("hold").className = "";
      }
    }
    $("sliderlabel").textContent = tiltSource === "device" ? "tilt" : "raise";
  }

  window.addEventListener("resize", render);
  window.addEventListener("orientationchange", render);
  // A link that goes quiet shows without waiting for a touch.
  setInterval(() => { if (!link.fresh()) render(); }, 250);
  render();
})();
