// What both pages share: the access token, the state WebSocket with
// reconnection and its freshness, the e-stop calls, and small drawing
// helpers.
//
// The token: the page was opened with ?token=T; the server answered with
// the token as an HttpOnly cookie (SameSite=Strict), which the browser
// sends with every later request of this origin — the API calls, the
// WebSocket, the links between the pages. So the script never holds it,
// and it takes it out of the address bar (and history) at once.
"use strict";

const Dex = (() => {
  if (new URLSearchParams(location.search).has("token")) {
    const u = new URL(location.href);
    u.searchParams.delete("token");
    history.replaceState(null, "", u.pathname + u.search + u.hash);
  }

  // No timely document for this long means the link is gone (as long as a
  // heartbeat takes to go stale): the server sends up to 30 a second. A document is timely when it is not far
  // behind the server's clock: a busy browser queues the socket's
  // messages, and one taken seconds late must not pass for the present.
  const LINK_STALE_MS = 2000;
  // A document this far behind is not drawn unless nothing was for as
  // long (the page catches up instead of drawing every late one).
  const SKIP_LAG_MS = 250;

  function api(method, path, body) {
    const init = { method, credentials: "same-origin" };
    if (body !== undefined) {
      init.headers = { "Content-Type": "application/json" };
      init.body = JSON.stringify(body);
    }
    return fetch(path, init).then(async r => {
      const text = await r.text();
      let json = null;
      try { json = JSON.parse(text); } catch (_) { /* not JSON */ }
      if (!r.ok) throw new Error(json && json.error ? json.error : text || r.statusText);
      return json;
    });
  }

  // Latch the stop; clear it (the caller has asked the operator).
  const latch = () => api("POST", "/api/estop");
  const clearConfirmed = () => api("POST", "/api/estop/clear", { confirm: true });

  // Opens the state socket; onState(doc) for each document to draw,
  // onOpen(ws) on each (re)connection, onStatus(text) for the connection
  // line. The returned link says whether it is fresh (open, a timely
  // document within LINK_STALE_MS) and since when it has had none.
  //
  // How late a document is: its `time_ns` (the server's monotonic clock)
  // against this page's clock, less the smallest such difference seen on
  // this connection (the clocks' offset plus the least transit time),
  // which may creep up by 1 ms a second (clocks of two machines drift).
  function connect({ onState, onOpen, onStatus }) {
    let ws = null;
    let retry = 250;
    let open_ = false;
    let lastDocAt = 0;    // the last timely document's arrival
    let lastDrawn = 0;
    let base = null, baseAt = 0;
    function open() {
      const proto = location.protocol === "https:" ? "wss:" : "ws:";
      ws = new WebSocket(proto + "//" + location.host + "/ws");
      ws.binaryType = "arraybuffer";
      ws.onopen = () => { retry = 250; open_ = true; base = null; onStatus && onStatus("connected"); onOpen && onOpen(ws); };
      ws.onmessage = ev => {
        if (typeof ev.data !== "string") return;
        let doc;
        try { doc = JSON.parse(ev.data); } catch (_) { return; }
        if (doc.type !== "state") return;
        const now = performance.now();
        const d = now - doc.time_ns / 1e6;
        base = base == null ? d : Math.min(base + (now - baseAt) * 1e-3, d);
        baseAt = now;
        const lag = d - base;
        if (lag < LINK_STALE_MS) lastDocAt = now;
        if (lag < SKIP_LAG_MS || now - lastDrawn > SKIP_LAG_MS) { lastDrawn = now; onState(doc); }
      };
      ws.onclose = () => {
        open_ = false;
        onStatus && onStatus("disconnected: retrying");
        setTimeout(open, retry);
        retry = Math.min(retry * 2, 4000);
      };
    }
    open();
    return {
      send: data => { if (ws && ws.readyState === 1) { ws.send(data); return true; } return false; },
      fresh: () => open_ && lastDocAt > 0 && performance.now() - lastDocAt < LINK_STALE_MS,
      open: () => open_,
      // ms since the last document (null: none yet).
      sinceDoc: () => (lastDocAt > 0 ? performance.now() - lastDocAt : null),
    };
  }

  // A canvas sized to its CSS box in device pixels; returns its 2D context
  // scaled so drawing is in CSS pixels.
  function fit(canvas) {
    const r = canvas.getBoundingClientRect();
    const dpr = window.devicePixelRatio || 1;
    const w = Math.max(1, Math.round(r.width * dpr)), h = Math.max(1, Math.round(r.height * dpr));
    if (canvas.width !== w || canvas.height !== h) { canvas.width = w; canvas.height = h; }
    const g = canvas.getContext("2d");
    g.setTransform(dpr, 0, 0, dpr, 0, 0);
    return { g, w: r.width, h: r.height };
  }

  const FINGERS = ["thumb", "index", "middle", "ring"];
  const FINGER_COLORS = ["#e4572e", "#29a0d6", "#76b041", "#b86bd6"];

  return { api, latch, clearConfirmed, connect, fit, FINGERS, FINGER_COLORS };
})();
