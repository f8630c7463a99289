// What both pages share: the access token (from ?token=, kept for the
// WebSocket and the API calls), the state WebSocket with reconnection,
// and small drawing helpers.
"use strict";

const Dex = (() => {
  const token = new URLSearchParams(location.search).get("token");

  function withToken(path) {
    return token ? path + (path.includes("?") ? "&" : "?") + "token=" + encodeURIComponent(token) : path;
  }

  function api(method, path) {
    const headers = token ? { Authorization: "Bearer " + token } : {};
    return fetch(path, { method, headers }).then(async r => {
      const body = await r.text();
      let json = null;
      try { json = JSON.parse(body); } catch (_) { /* not JSON */ }
      if (!r.ok) throw new Error(json && json.error ? json.error : body || r.statusText);
      return json;
    });
  }

  // Opens the state socket; onState(doc) for each document, onOpen(ws) on
  // each (re)connection, onStatus(text) for the connection line.
  function connect({ onState, onOpen, onStatus }) {
    let ws = null;
    let retry = 250;
    function open() {
      const proto = location.protocol === "https:" ? "wss:" : "ws:";
      ws = new WebSocket(proto + "//" + location.host + withToken("/ws"));
      ws.binaryType = "arraybuffer";
      ws.onopen = () => { retry = 250; onStatus && onStatus("connected"); onOpen && onOpen(ws); };
      ws.onmessage = ev => {
        if (typeof ev.data !== "string") return;
        let doc;
        try { doc = JSON.parse(ev.data); } catch (_) { return; }
        if (doc.type === "state") onState(doc);
      };
      ws.onclose = () => {
        onStatus && onStatus("disconnected: retrying");
        setTimeout(open, retry);
        retry = Math.min(retry * 2, 4000);
      };
    }
    open();
    return { send: data => { if (ws && ws.readyState === 1) { ws.send(data); return true; } return false; } };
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

  return { token, withToken, api, connect, fit, FINGERS, FINGER_COLORS };
})();
