//! Synthesised TUIO 1.1 input: single bundles for tests, and
//! [`TraceBuilder`], which turns scripted finger paths (and device tilt)
//! into a timed trace, as a TUIO tracker would have sent them, for tests
//! and for the recorded task traces.
//!
//! Every frame is one bundle `source`, `alive`, one `set` per live cursor,
//! `fseq` (counting from 1), plus `/dexctl/accel` when the script tilts;
//! velocities are the slopes of the scripted path, so the decoder sees what
//! a tracker would report.

use std::time::Duration;

use rosc::{OscBundle, OscMessage, OscPacket, OscTime, OscType, encoder};

use super::tilt::gravity_for_pitch;
use super::trace::TraceRecord;
use super::tuio::{ACCEL_ADDRESS, CURSOR_PROFILE};

/// The arguments of one `/tuio/2Dcur set`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SetArgs {
    pub session: i32,
    pub x: f32,
    pub y: f32,
    pub vx: f32,
    pub vy: f32,
    pub accel: f32,
}

impl SetArgs {
    /// A cursor at rest at (x, y).
    pub fn at(session: i32, x: f32, y: f32) -> Self {
        Self {
            session,
            x,
            y,
            vx: 0.0,
            vy: 0.0,
            accel: 0.0,
        }
    }

    /// The same with a velocity.
    pub fn moving(self, vx: f32, vy: f32) -> Self {
        Self { vx, vy, ..self }
    }
}

fn cur(args: Vec<OscType>) -> OscPacket {
    OscPacket::Message(OscMessage {
        addr: CURSOR_PROFILE.to_string(),
        args,
    })
}

fn s(v: &str) -> OscType {
    OscType::String(v.to_string())
}

/// The messages of one frame, for nesting or sending.
pub fn cursor_messages(
    source: Option<&str>,
    alive: &[i32],
    sets: &[SetArgs],
    fseq: i32,
) -> Vec<OscPacket> {
    let mut out = Vec::with_capacity(sets.len() + 3);
    if let Some(src) = source {
        out.push(cur(vec![s("source"), s(src)]));
    }
    let mut a = vec![s("alive")];
    a.extend(alive.iter().map(|&id| OscType::Int(id)));
    out.push(cur(a));
    for p in sets {
        out.push(cur(vec![
            s("set"),
            OscType::Int(p.session),
            OscType::Float(p.x),
            OscType::Float(p.y),
            OscType::Float(p.vx),
            OscType::Float(p.vy),
            OscType::Float(p.accel),
        ]));
    }
    out.push(cur(vec![s("fseq"), OscType::Int(fseq)]));
    out
}

/// The `/dexctl/accel` message.
pub fn accel_message(g: [f32; 3]) -> OscPacket {
    OscPacket::Message(OscMessage {
        addr: ACCEL_ADDRESS.to_string(),
        args: g.iter().map(|&v| OscType::Float(v)).collect(),
    })
}

/// A bundle of `content` with the "immediately" time tag.
pub fn bundle(content: Vec<OscPacket>) -> OscPacket {
    OscPacket::Bundle(OscBundle {
        timetag: OscTime {
            seconds: 0,
            fractional: 1,
        },
        content,
    })
}

/// Encodes a packet.
pub fn encode(packet: &OscPacket) -> Vec<u8> {
    let mut out = Vec::new();
    match encoder::encode_into(packet, &mut out) {
        Ok(_) => out,
        Err(never) => match never {},
    }
}

/// One TUIO 1.1 frame as a datagram.
pub fn cursor_bundle(source: Option<&str>, alive: &[i32], sets: &[SetArgs], fseq: i32) -> Vec<u8> {
    encode(&bundle(cursor_messages(source, alive, sets, fseq)))
}

/// A `/dexctl/accel` bundle as a datagram.
pub fn accel_bundle(g: [f32; 3]) -> Vec<u8> {
    encode(&bundle(vec![accel_message(g)]))
}

/// A scripted touch: one session id through timed waypoints, linearly
/// interpolated; it touches from its first waypoint to its last.
#[derive(Debug, Clone, PartialEq)]
pub struct Stroke {
    session: i32,
    /// (t s, x, y), in time order.
    points: Vec<(f64, f32, f32)>,
}

impl Stroke {
    /// A stroke of session id `session` (no waypoints yet).
    pub fn new(session: i32) -> Self {
        Self {
            session,
            points: Vec::new(),
        }
    }

    /// Adds a waypoint: at `t_s` the touch is at (x, y). Waypoints must come
    /// in time order; an earlier one is placed at the last time.
    pub fn at(mut self, t_s: f64, x: f32, y: f32) -> Self {
        let t = self.points.last().map_or(t_s, |p| t_s.max(p.0));
        self.points.push((t, x, y));
        self
    }

    /// Stays where the last waypoint is until `t_s`.
    pub fn hold_until(self, t_s: f64) -> Self {
        match self.points.last().copied() {
            Some((_, x, y)) => self.at(t_s, x, y),
            None => self,
        }
    }

    fn span(&self) -> Option<(f64, f64)> {
        Some((self.points.first()?.0, self.points.last()?.0))
    }

    /// Position and velocity at `t`, if touching then.
    fn sample(&self, t: f64) -> Option<SetArgs> {
        let (t0, t1) = self.span()?;
        if t < t0 || t > t1 {
            return None;
        }
        let seg = self.points.windows(2).find(|w| t >= w[0].0 && t <= w[1].0);
        let Some([a, b]) = seg else {
            let (_, x, y) = self.points[0];
            return Some(SetArgs::at(self.session, x, y));
        };
        let dt = b.0 - a.0;
        if dt <= 0.0 {
            return Some(SetArgs::at(self.session, b.1, b.2));
        }
        let u = ((t - a.0) / dt) as f32;
        let vx = ((b.1 - a.1) as f64 / dt) as f32;
        let vy = ((b.2 - a.2) as f64 / dt) as f32;
        Some(SetArgs::at(self.session, a.1 + (b.1 - a.1) * u, a.2 + (b.2 - a.2) * u).moving(vx, vy))
    }
}

/// Builds a trace from strokes and tilt spans, one frame per period.
#[derive(Debug, Clone)]
pub struct TraceBuilder {
    source: String,
    period: Duration,
    strokes: Vec<Stroke>,
    /// (from s, to s, pitch degrees).
    tilts: Vec<(f64, f64, f64)>,
    tail_s: f64,
}

impl TraceBuilder {
    /// A builder whose frames come from `source` (`name@address`), every 10 ms.
    pub fn new(source: &str) -> Self {
        Self {
            source: source.to_string(),
            period: Duration::from_millis(10),
            strokes: Vec::new(),
            tilts: Vec::new(),
            tail_s: 0.1,
        }
    }

    /// The frame period (a tracker's rate).
    pub fn period(mut self, period: Duration) -> Self {
        self.period = period.max(Duration::from_micros(100));
        self
    }

    /// Adds a touch.
    pub fn stroke(mut self, stroke: Stroke) -> Self {
        self.strokes.push(stroke);
        self
    }

    /// Pitches the device by `pitch_deg` from `from_s` to `to_s` (level
    /// otherwise, once any tilt is scripted).
    pub fn tilt(mut self, from_s: f64, to_s: f64, pitch_deg: f64) -> Self {
        self.tilts.push((from_s, to_s, pitch_deg));
        self
    }

    /// Frames sent after the last stroke ends, s (so its lift is seen).
    pub fn tail(mut self, tail_s: f64) -> Self {
        self.tail_s = tail_s.max(0.0);
        self
    }

    /// The trace: one datagram per frame from t = 0 to the end of the
    /// script plus the tail.
    pub fn build(&self) -> Vec<TraceRecord> {
        let end = self
            .strokes
            .iter()
            .filter_map(Stroke::span)
            .map(|s| s.1)
            .chain(self.tilts.iter().map(|t| t.1))
            .fold(0.0, f64::max)
            + self.tail_s;
        let period_ns = self.period.as_nanos() as u64;
        let mut out = Vec::new();
        let mut fseq = 1i32;
        let mut t_ns = 0u64;
        while t_ns as f64 * 1e-9 <= end + 1e-12 {
            let t = t_ns as f64 * 1e-9;
            let sets: Vec<SetArgs> = self.strokes.iter().filter_map(|s| s.sample(t)).collect();
            let alive: Vec<i32> = sets.iter().map(|s| s.session).collect();
            let mut msgs = cursor_messages(Some(&self.source), &alive, &sets, fseq);
            if !self.tilts.is_empty() {
                let pitch = self
                    .tilts
                    .iter()
                    .find(|(a, b, _)| t >= *a && t < *b)
                    .map_or(0.0, |x| x.2);
                msgs.insert(0, accel_message(gravity_for_pitch(pitch)));
            }
            out.push(TraceRecord {
                t_ns,
                datagram: encode(&bundle(msgs)),
            });
            fseq = fseq.wrapping_add(1);
            t_ns += period_ns;
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::teleop::tuio::{CursorEvent, TuioDecoder};

    fn decode_all(trace: &[TraceRecord]) -> (TuioDecoder, Vec<crate::teleop::tuio::Frame>) {
        let mut dec = TuioDecoder::new();
        let mut frames = Vec::new();
        for r in trace {
            dec.feed(&r.datagram, r.t_ns, &mut frames);
        }
        (dec, frames)
    }

    #[test]
    fn a_stroke_is_sampled_every_period_with_its_velocity() {
        let trace = TraceBuilder::new("script@local")
            .stroke(Stroke::new(3).at(0.0, 0.2, 0.5).at(1.0, 0.6, 0.5))
            .tail(0.05)
            .build();
        // 0 .. 1.05 s every 10 ms.
        assert_eq!(trace.len(), 106);
        assert_eq!(trace[50].t_ns, 500_000_000);
        let (dec, frames) = decode_all(&trace);
        assert_eq!(frames.len(), 106);
        assert_eq!(dec.counters().dropped(), 0);
        let mid = frames[50].events[0];
        let CursorEvent::Updated(c) = mid else {
            panic!("{mid:?}")
        };
        assert!(
            (c.x - 0.4).abs() < 1e-5 && (c.vx - 0.4).abs() < 1e-5,
            "{c:?}"
        );
        assert!(matches!(frames[0].events[0], CursorEvent::Added(_)));
        assert!(matches!(frames[101].events[0], CursorEvent::Removed(_)));
        assert_eq!(dec.cursors().count(), 0);
    }

    #[test]
    fn tilt_spans_send_the_attitude_in_every_frame() {
        let trace = TraceBuilder::new("script@local")
            .tilt(0.1, 0.2, 30.0)
            .tail(0.0)
            .build();
        let mut dec = TuioDecoder::new();
        let mut frames = Vec::new();
        dec.feed(&trace[15].datagram, 1, &mut frames);
        let g = dec.attitude().unwrap().g;
        assert!((g[1] + 0.5).abs() < 1e-6, "{g:?}");
        dec.feed(&trace[20].datagram, 2, &mut frames);
        assert_eq!(dec.attitude().unwrap().g[1], 0.0);
    }

    #[test]
    fn waypoints_out_of_order_do_not_run_time_backwards() {
        let s = Stroke::new(1).at(1.0, 0.1, 0.1).at(0.5, 0.9, 0.9);
        assert_eq!(s.span(), Some((1.0, 1.0)));
    }
}
