// OSC 1.0 encoding of the TUIO 1.1 packets the touch page sends: strings
// (NUL-terminated, padded to 4 bytes), int32 and float32 (big-endian),
// messages with their type-tag string, and bundles ("#bundle", time tag,
// size-prefixed elements). Only what TUIO needs; decoding is the server's
// and the mapper's business.
"use strict";

const OSC = (() => {
  const enc = new TextEncoder();

  function pad4(n) { return (n + 3) & ~3; }

  function str(s) {
    const b = enc.encode(s);
    const out = new Uint8Array(pad4(b.length + 1));
    out.set(b);
    return out;
  }

  // One argument: {t: "s"|"i"|"f", v}.
  function arg(a) {
    if (a.t === "s") return str(a.v);
    const out = new Uint8Array(4);
    const dv = new DataView(out.buffer);
    if (a.t === "i") dv.setInt32(0, a.v | 0, false);
    else dv.setFloat32(0, a.v, false);
    return out;
  }

  function concat(parts) {
    const n = parts.reduce((s, p) => s + p.length, 0);
    const out = new Uint8Array(n);
    let o = 0;
    for (const p of parts) { out.set(p, o); o += p.length; }
    return out;
  }

  // message("/tuio/2Dcur", [{t:"s",v:"alive"}, {t:"i",v:3}])
  function message(address, args) {
    return concat([str(address), str("," + args.map(a => a.t).join("")), ...args.map(arg)]);
  }

  // A bundle of encoded elements with the time tag "immediately" (0, 1).
  function bundle(elements) {
    const head = new Uint8Array(16);
    head.set(str("#bundle"));
    new DataView(head.buffer).setUint32(12, 1, false);
    const parts = [head];
    for (const e of elements) {
      const size = new Uint8Array(4);
      new DataView(size.buffer).setInt32(0, e.length, false);
      parts.push(size, e);
    }
    return concat(parts);
  }

  const s = v => ({ t: "s", v });
  const i = v => ({ t: "i", v });
  const f = v => ({ t: "f", v });

  // One TUIO 1.1 frame: source, alive, one set per cursor, fseq, and
  // /dexctl/accel when the page has an attitude. cursors: [{id, x, y, vx, vy, a}].
  function tuioFrame(source, cursors, fseq, gravity) {
    const cur = args => message("/tuio/2Dcur", args);
    const els = [cur([s("source"), s(source)]), cur([s("alive"), ...cursors.map(c => i(c.id))])];
    for (const c of cursors) {
      els.push(cur([s("set"), i(c.id), f(c.x), f(c.y), f(c.vx), f(c.vy), f(c.a)]));
    }
    els.push(cur([s("fseq"), i(fseq)]));
    if (gravity) els.push(message("/dexctl/accel", gravity.map(f)));
    return bundle(els);
  }

  return { message, bundle, tuioFrame, s, i, f };
})();
