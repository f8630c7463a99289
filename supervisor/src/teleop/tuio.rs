//! TUIO 1.1 decoding, sans IO: datagrams in (with their arrival time),
//! applied frames of `/tuio/2Dcur` cursors and the device attitude out.
//!
//! Processing follows the reference client (TUIO_CPP's `TuioClient`): a
//! frame's `alive` and `set` messages are buffered and applied together at
//! its `fseq`; a frame older than the current one is late and dropped, unless
//! the sequence jumped back by more than [`LATE_JUMP_BACK`] (a tracker that
//! restarted). Where this decoder differs, and why:
//! - **A frame counter per source.** Cursors are keyed by (source, session
//!   id) and every source has its own current frame, so two trackers neither
//!   mix their cursors nor mark each other's frames late (the reference
//!   client shares one counter). A bundle without a `source` message belongs
//!   to the default source (named `""`); the source string is kept as sent
//!   (`name@address`).
//! - **fseq ≤ 0 is always applied** (as the reference does), and fseq 0
//!   also resets the source's counter, so a tracker restarting from 0 is
//!   followed at once even when it had sent fewer than 100 frames.
//! - **Bad input is counted and dropped, never fatal** ([`DropCounters`]):
//!   a datagram that is not OSC (or has trailing bytes) is dropped whole; a
//!   malformed message is dropped alone and the rest of its bundle is used,
//!   so one bad `set` does not freeze every finger. Coordinates within
//!   [`RANGE_TOLERANCE`] outside 0..1 (trackers round at the edges) are
//!   clamped and counted; farther out, or NaN/infinite anywhere, the `set`
//!   is rejected and the cursor keeps its last position. Other TUIO
//!   profiles (`/tuio/2Dobj`, `/tuio/2Dblb`, ...) are counted and ignored.
//! - Memory is bounded: at most [`MAX_SOURCES`] sources and
//!   [`MAX_CURSORS_PER_SOURCE`] cursors each; the excess is counted.
//!   A full table never locks a tracker out: a new source takes the place
//!   of one silent for longer than the source timeout (`teleop.
//!   source_timeout_s`, default [`DEFAULT_SOURCE_TIMEOUT_S`]; its cursors
//!   end, as `Removed` events in a frame of their own), or else of the
//!   longest-silent source that holds no cursor (it loses nothing: its
//!   next datagram registers it again). Only while every other place holds
//!   a cursor heard within the timeout is a new source refused.
//!
//! `/dexctl/accel fx fy fz` (in g, device axes) is not framed: it updates
//! [`TuioDecoder::attitude`] as soon as it arrives.

use rosc::{OscMessage, OscPacket, OscType};

/// A frame this far (or less) behind the current one is late; farther back
/// is taken as a restarted tracker.
pub const LATE_JUMP_BACK: i64 = 100;
/// Sources kept at once (the default source included); see the module
/// documentation for which gives its place to a new one.
pub const MAX_SOURCES: usize = 16;
/// How long a source may be silent before it can be forgotten, s.
pub const DEFAULT_SOURCE_TIMEOUT_S: f64 = 2.0;
/// Live cursors kept per source.
pub const MAX_CURSORS_PER_SOURCE: usize = 32;
/// How far outside 0..1 a coordinate is still clamped rather than rejected.
pub const RANGE_TOLERANCE: f32 = 0.05;
/// Deepest bundle nesting followed.
pub const MAX_NESTING: usize = 8;
/// The OSC address of the cursor profile.
pub const CURSOR_PROFILE: &str = "/tuio/2Dcur";
/// The OSC address of the device attitude.
pub const ACCEL_ADDRESS: &str = "/dexctl/accel";

/// Index of a source in [`TuioDecoder::source_name`]; 0 is the default
/// source (bundles without a `source` message).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Default)]
pub struct SourceId(pub u16);

/// A cursor's identity: its tracker and the tracker's session id.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct CursorKey {
    pub source: SourceId,
    pub session: i32,
}

/// One live touch, as last set by its tracker.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cursor {
    pub key: CursorKey,
    /// Position on the surface, normalized 0..1, origin top left (y down).
    pub x: f32,
    pub y: f32,
    /// Velocity as the tracker sent it, surface widths (heights) per second.
    pub vx: f32,
    pub vy: f32,
    /// Motion acceleration as the tracker sent it.
    pub accel: f32,
    /// Arrival time of the datagram that last set it, ns (caller's clock).
    pub updated_ns: u64,
}

/// What a frame did to one cursor.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum CursorEvent {
    /// A session id seen for the first time (touch down).
    Added(Cursor),
    /// A `set` for a live cursor.
    Updated(Cursor),
    /// The session id dropped out of `alive` (lifted); its last state.
    Removed(Cursor),
}

impl CursorEvent {
    /// The cursor the event is about.
    pub fn cursor(&self) -> &Cursor {
        match self {
            Self::Added(c) | Self::Updated(c) | Self::Removed(c) => c,
        }
    }
}

/// One applied frame of one source.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    pub source: SourceId,
    /// The frame's `fseq` (−1 for trackers that do not count).
    pub fseq: i32,
    /// Arrival time of its datagram, ns.
    pub now_ns: u64,
    /// Removals first, then additions and updates in `set` order.
    pub events: Vec<CursorEvent>,
}

/// The device's gravity vector from `/dexctl/accel`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Attitude {
    /// fx, fy, fz in g, device axes.
    pub g: [f32; 3],
    /// Arrival time, ns.
    pub received_ns: u64,
}

/// Why input was dropped (or, for `Clamped` and `LateFrame`, adjusted or
/// skipped as the rules say).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DropReason {
    /// Not an OSC packet, or bytes after it.
    NotOsc,
    /// An OSC address that is neither TUIO nor `/dexctl/accel`.
    UnknownAddress,
    /// A TUIO profile other than `/tuio/2Dcur`.
    UnknownProfile,
    /// A `/tuio/2Dcur` command other than source/alive/set/fseq.
    UnknownCommand,
    /// Wrong number or types of arguments.
    BadArguments,
    /// NaN or infinity in a number.
    NonFinite,
    /// x or y farther than [`RANGE_TOLERANCE`] outside 0..1.
    OutOfRange,
    /// x or y slightly outside 0..1, clamped (the `set` was used).
    Clamped,
    /// A frame older than its source's current one.
    LateFrame,
    /// More than [`MAX_SOURCES`] sources.
    TooManySources,
    /// More than [`MAX_CURSORS_PER_SOURCE`] cursors in one source.
    TooManyCursors,
    /// Bundles nested deeper than [`MAX_NESTING`].
    TooDeep,
}

/// Counts of dropped or adjusted input, one field per [`DropReason`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct DropCounters {
    pub not_osc: u64,
    pub unknown_address: u64,
    pub unknown_profile: u64,
    pub unknown_command: u64,
    pub bad_arguments: u64,
    pub non_finite: u64,
    pub out_of_range: u64,
    pub clamped: u64,
    pub late_frames: u64,
    pub too_many_sources: u64,
    pub too_many_cursors: u64,
    pub too_deep: u64,
}

impl DropCounters {
    fn count(&mut self, reason: DropReason) {
        let c = match reason {
            DropReason::NotOsc => &mut self.not_osc,
            DropReason::UnknownAddress => &mut self.unknown_address,
            DropReason::UnknownProfile => &mut self.unknown_profile,
            DropReason::UnknownCommand => &mut self.unknown_command,
            DropReason::BadArguments => &mut self.bad_arguments,
            DropReason::NonFinite => &mut self.non_finite,
            DropReason::OutOfRange => &mut self.out_of_range,
            DropReason::Clamped => &mut self.clamped,
            DropReason::LateFrame => &mut self.late_frames,
            DropReason::TooManySources => &mut self.too_many_sources,
            DropReason::TooManyCursors => &mut self.too_many_cursors,
            DropReason::TooDeep => &mut self.too_deep,
        };
        *c += 1;
    }

    /// Everything dropped (clamped values were used, so they do not count).
    pub fn dropped(&self) -> u64 {
        self.not_osc
            + self.unknown_address
            + self.unknown_profile
            + self.unknown_command
            + self.bad_arguments
            + self.non_finite
            + self.out_of_range
            + self.late_frames
            + self.too_many_sources
            + self.too_many_cursors
            + self.too_deep
    }
}

/// A `set` waiting for its frame's `fseq`.
#[derive(Debug, Clone, Copy)]
struct PendingSet {
    session: i32,
    x: f32,
    y: f32,
    vx: f32,
    vy: f32,
    accel: f32,
}

#[derive(Debug, Default)]
struct SourceState {
    name: String,
    /// The last applied positive fseq; `None` before the first frame.
    current_frame: Option<i32>,
    pending_alive: Option<Vec<i32>>,
    pending_sets: Vec<PendingSet>,
    cursors: Vec<Cursor>,
    /// When a message of it last arrived, ns.
    heard_ns: u64,
}

/// The decoder: feed it datagrams, read the frames it applies.
#[derive(Debug)]
pub struct TuioDecoder {
    sources: Vec<SourceState>,
    attitude: Option<Attitude>,
    counters: DropCounters,
    frames_applied: u64,
    source_timeout_ns: u64,
    forgotten: u64,
}

impl Default for TuioDecoder {
    fn default() -> Self {
        Self::new()
    }
}

impl TuioDecoder {
    /// A decoder that has seen nothing (only the default source exists).
    pub fn new() -> Self {
        Self::with_source_timeout(DEFAULT_SOURCE_TIMEOUT_S)
    }

    /// A decoder that may forget a source silent for `timeout_s` seconds.
    pub fn with_source_timeout(timeout_s: f64) -> Self {
        Self {
            sources: vec![SourceState::default()],
            attitude: None,
            counters: DropCounters::default(),
            frames_applied: 0,
            source_timeout_ns: (timeout_s.max(0.0) * 1e9) as u64,
            forgotten: 0,
        }
    }

    /// Sources forgotten so far to make room for new ones.
    pub fn sources_forgotten(&self) -> u64 {
        self.forgotten
    }

    /// Decodes one datagram that arrived at `now_ns` and appends the frames
    /// it applied (zero, one, or several for a bundle of bundles) to
    /// `frames`. Never fails: bad input is counted in [`Self::counters`].
    pub fn feed(&mut self, datagram: &[u8], now_ns: u64, frames: &mut Vec<Frame>) {
        let packet = match rosc::decoder::decode_udp(datagram) {
            Ok(([], packet)) => packet,
            _ => return self.counters.count(DropReason::NotOsc),
        };
        let mut source = Some(SourceId(0));
        self.walk(&packet, 0, &mut source, now_ns, frames);
    }

    fn walk(
        &mut self,
        packet: &OscPacket,
        depth: usize,
        source: &mut Option<SourceId>,
        now_ns: u64,
        frames: &mut Vec<Frame>,
    ) {
        match packet {
            OscPacket::Message(m) => self.message(m, source, now_ns, frames),
            OscPacket::Bundle(_) if depth >= MAX_NESTING => {
                self.counters.count(DropReason::TooDeep)
            }
            OscPacket::Bundle(b) => {
                for p in &b.content {
                    self.walk(p, depth + 1, source, now_ns, frames);
                }
            }
        }
    }

    fn message(
        &mut self,
        m: &OscMessage,
        source: &mut Option<SourceId>,
        now_ns: u64,
        frames: &mut Vec<Frame>,
    ) {
        if m.addr == ACCEL_ADDRESS {
            return self.accel(&m.args, now_ns);
        }
        if m.addr != CURSOR_PROFILE {
            let reason = if m.addr.starts_with("/tuio/") {
                DropReason::UnknownProfile
            } else {
                DropReason::UnknownAddress
            };
            return self.counters.count(reason);
        }
        let Some(OscType::String(cmd)) = m.args.first() else {
            return self.counters.count(DropReason::BadArguments);
        };
        let args = &m.args[1..];
        match cmd.as_str() {
            "source" => match args {
                [OscType::String(name)] => {
                    *source = self.source_id(name, now_ns, frames);
                    if source.is_none() {
                        self.counters.count(DropReason::TooManySources);
                    }
                }
                _ => self.counters.count(DropReason::BadArguments),
            },
            _ => {
                // The rest of a refused source's bundle is ignored (counted once).
                let Some(src) = *source else { return };
                self.command(src, cmd, args, now_ns, frames);
            }
        }
    }

    fn command(
        &mut self,
        src: SourceId,
        cmd: &str,
        args: &[OscType],
        now_ns: u64,
        frames: &mut Vec<Frame>,
    ) {
        self.state(src).heard_ns = now_ns;
        match cmd {
            "alive" => self.alive(src, args),
            "set" => self.set(src, args),
            "fseq" => match args {
                [a] => match int(a) {
                    Some(f) => self.fseq(src, f, now_ns, frames),
                    None => self.counters.count(DropReason::BadArguments),
                },
                _ => self.counters.count(DropReason::BadArguments),
            },
            _ => self.counters.count(DropReason::UnknownCommand),
        }
    }

    /// The id of source `name`, registering it if there is room or a
    /// place can be freed (see the module documentation).
    fn source_id(&mut self, name: &str, now_ns: u64, frames: &mut Vec<Frame>) -> Option<SourceId> {
        if let Some(i) = self.sources.iter().position(|s| s.name == name) {
            self.sources[i].heard_ns = now_ns;
            return u16::try_from(i).ok().map(SourceId);
        }
        let fresh = SourceState {
            name: name.to_string(),
            heard_ns: now_ns,
            ..SourceState::default()
        };
        if self.sources.len() < MAX_SOURCES {
            self.sources.push(fresh);
            return u16::try_from(self.sources.len() - 1).ok().map(SourceId);
        }
        let i = self.place_to_free(now_ns)?;
        let id = SourceId(u16::try_from(i).ok()?);
        let old = std::mem::replace(&mut self.sources[i], fresh);
        self.forgotten += 1;
        if !old.cursors.is_empty() {
            frames.push(Frame {
                source: id,
                fseq: old.current_frame.unwrap_or(0),
                now_ns,
                events: old.cursors.into_iter().map(CursorEvent::Removed).collect(),
            });
        }
        Some(id)
    }

    /// The place a new source may take: the longest-silent source silent
    /// past the timeout, else the longest-silent one without a cursor
    /// (never the default source, whose id bundles without a `source`
    /// message use).
    fn place_to_free(&self, now_ns: u64) -> Option<usize> {
        let silent = |s: &SourceState| now_ns.saturating_sub(s.heard_ns);
        let oldest = |pick: &dyn Fn(&SourceState) -> bool| {
            self.sources
                .iter()
                .enumerate()
                .skip(1)
                .filter(|(_, s)| pick(s))
                .max_by_key(|(_, s)| silent(s))
                .map(|(i, _)| i)
        };
        oldest(&|s| silent(s) > self.source_timeout_ns)
            .or_else(|| oldest(&|s| s.cursors.is_empty()))
    }

    fn state(&mut self, source: SourceId) -> &mut SourceState {
        // Ids are only made by `source_id`, so the index exists.
        &mut self.sources[usize::from(source.0)]
    }

    fn alive(&mut self, source: SourceId, args: &[OscType]) {
        let mut ids = Vec::with_capacity(args.len().min(MAX_CURSORS_PER_SOURCE));
        for a in args {
            let Some(id) = int(a) else {
                return self.counters.count(DropReason::BadArguments);
            };
            if !ids.contains(&id) {
                ids.push(id);
            }
        }
        if ids.len() > MAX_CURSORS_PER_SOURCE {
            ids.truncate(MAX_CURSORS_PER_SOURCE);
            self.counters.count(DropReason::TooManyCursors);
        }
        self.state(source).pending_alive = Some(ids);
    }

    fn set(&mut self, source: SourceId, args: &[OscType]) {
        let [s, rest @ ..] = args else {
            return self.counters.count(DropReason::BadArguments);
        };
        let nums: Option<Vec<f32>> = rest.iter().map(float).collect();
        let (Some(session), Some(nums)) = (int(s), nums) else {
            return self.counters.count(DropReason::BadArguments);
        };
        let [x, y, vx, vy, accel] = nums[..] else {
            return self.counters.count(DropReason::BadArguments);
        };
        if nums.iter().any(|v| !v.is_finite()) {
            return self.counters.count(DropReason::NonFinite);
        }
        let (lo, hi) = (-RANGE_TOLERANCE, 1.0 + RANGE_TOLERANCE);
        if !(lo..=hi).contains(&x) || !(lo..=hi).contains(&y) {
            return self.counters.count(DropReason::OutOfRange);
        }
        if !(0.0..=1.0).contains(&x) || !(0.0..=1.0).contains(&y) {
            self.counters.count(DropReason::Clamped);
        }
        let set = PendingSet {
            session,
            x: x.clamp(0.0, 1.0),
            y: y.clamp(0.0, 1.0),
            vx,
            vy,
            accel,
        };
        let pending = &mut self.state(source).pending_sets;
        // A later set of the same session in one frame replaces the earlier.
        if let Some(p) = pending.iter_mut().find(|p| p.session == session) {
            *p = set;
        } else if pending.len() < MAX_CURSORS_PER_SOURCE {
            pending.push(set);
        } else {
            self.counters.count(DropReason::TooManyCursors);
        }
    }

    fn fseq(&mut self, source: SourceId, fseq: i32, now_ns: u64, frames: &mut Vec<Frame>) {
        let st = self.state(source);
        let late = match st.current_frame {
            _ if fseq <= 0 => false,
            None => false,
            Some(cur) => fseq < cur && i64::from(cur) - i64::from(fseq) <= LATE_JUMP_BACK,
        };
        let alive = st.pending_alive.take();
        let sets = std::mem::take(&mut st.pending_sets);
        if late {
            return self.counters.count(DropReason::LateFrame);
        }
        if fseq >= 0 {
            st.current_frame = Some(fseq);
        }
        let mut events = Vec::new();
        let alive = alive.unwrap_or_else(|| {
            let known = st.cursors.iter().map(|c| c.key.session);
            known.chain(sets.iter().map(|s| s.session)).collect()
        });
        st.cursors.retain(|c| {
            let keep = alive.contains(&c.key.session);
            if !keep {
                events.push(CursorEvent::Removed(*c));
            }
            keep
        });
        let mut overflow = false;
        for s in sets.iter().filter(|s| alive.contains(&s.session)) {
            let cursor = Cursor {
                key: CursorKey {
                    source,
                    session: s.session,
                },
                x: s.x,
                y: s.y,
                vx: s.vx,
                vy: s.vy,
                accel: s.accel,
                updated_ns: now_ns,
            };
            if let Some(c) = st.cursors.iter_mut().find(|c| c.key == cursor.key) {
                *c = cursor;
                events.push(CursorEvent::Updated(cursor));
            } else if st.cursors.len() < MAX_CURSORS_PER_SOURCE {
                st.cursors.push(cursor);
                events.push(CursorEvent::Added(cursor));
            } else {
                overflow = true;
            }
        }
        if overflow {
            self.counters.count(DropReason::TooManyCursors);
        }
        self.frames_applied += 1;
        frames.push(Frame {
            source,
            fseq,
            now_ns,
            events,
        });
    }

    fn accel(&mut self, args: &[OscType], now_ns: u64) {
        let [fx, fy, fz] = args else {
            return self.counters.count(DropReason::BadArguments);
        };
        let (Some(fx), Some(fy), Some(fz)) = (float(fx), float(fy), float(fz)) else {
            return self.counters.count(DropReason::BadArguments);
        };
        if !(fx.is_finite() && fy.is_finite() && fz.is_finite()) {
            return self.counters.count(DropReason::NonFinite);
        }
        self.attitude = Some(Attitude {
            g: [fx, fy, fz],
            received_ns: now_ns,
        });
    }

    /// Every live cursor of every source.
    pub fn cursors(&self) -> impl Iterator<Item = &Cursor> {
        self.sources.iter().flat_map(|s| s.cursors.iter())
    }

    /// The latest attitude, if any arrived.
    pub fn attitude(&self) -> Option<Attitude> {
        self.attitude
    }

    /// Dropped and adjusted input so far.
    pub fn counters(&self) -> &DropCounters {
        &self.counters
    }

    /// Frames applied so far, all sources.
    pub fn frames_applied(&self) -> u64 {
        self.frames_applied
    }

    /// The name of a source as its tracker sent it (`""` for the default).
    pub fn source_name(&self, id: SourceId) -> Option<&str> {
        self.sources.get(usize::from(id.0)).map(|s| s.name.as_str())
    }

    /// The current frame of a source (`None` before its first positive fseq).
    pub fn current_frame(&self, id: SourceId) -> Option<i32> {
        self.sources
            .get(usize::from(id.0))
            .and_then(|s| s.current_frame)
    }
}

/// A session id or fseq: int32 as TUIO sends it, int64 accepted.
fn int(a: &OscType) -> Option<i32> {
    match a {
        OscType::Int(i) => Some(*i),
        OscType::Long(l) => i32::try_from(*l).ok(),
        _ => None,
    }
}

/// A coordinate: float32 as TUIO sends it; float64 and integers (an OSC
/// library sending a whole number as `i`) accepted.
fn float(a: &OscType) -> Option<f32> {
    match a {
        OscType::Float(f) => Some(*f),
        OscType::Double(d) => Some(*d as f32),
        OscType::Int(i) => Some(*i as f32),
        _ => None,
    }
}

#[cfg(test)]
#[path = "tuio_tests.rs"]
mod tests;
