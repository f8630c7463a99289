//! Finger registration: which TUIO cursor is which robot finger, and the
//! lift-and-replace clutch.
//!
//! As in the multi-touch telemanipulation paper, touches placed one after
//! another become the thumb, the index, the middle and the ring finger.
//! Beyond the paper (its future work):
//! - **Identity follows the session id.** While a cursor touches, its finger
//!   never changes, whatever the positions do: two touches that cross keep
//!   their fingers.
//! - **Re-identification.** A finger lifted and put down again within
//!   `reacquire_s` and within `reacquire_radius` (normalized surface units,
//!   Euclidean in x/y) of where it was lifted gets its identity back; among
//!   several candidates the nearest wins. A touch far from every recently
//!   lifted finger takes the first finger (thumb → ring) that is free; only
//!   when none is free does it take the one lifted earliest.
//! - **A fifth touch** (every finger taken) is ignored and counted
//!   ([`Registration::ignored_touches`]); it stays ignored until it lifts,
//!   even if a finger becomes free meanwhile, so a resting palm or a stray
//!   finger never takes over a robot finger mid-motion.
//! - **Clutch.** Lifting every finger opens the clutch ([`RegEvent::ClutchOpened`]):
//!   the robot holds. The next touch closes it ([`RegEvent::ClutchClosed`]):
//!   the mapping re-anchors (see `mapping`). The clutch starts open.
//!
//! Cursors of every source compete for the same four fingers, first come
//! first served: two trackers at once drive one hand, never two.
//!
//! Pure logic: time comes in with each frame (`Frame::now_ns`).

use super::tuio::{CursorEvent, CursorKey, Frame};

/// The robot's fingers in registration order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Finger {
    Thumb = 0,
    Index = 1,
    Middle = 2,
    Ring = 3,
}

/// Number of robot fingers.
pub const FINGER_COUNT: usize = 4;

impl Finger {
    /// Every finger, in registration order.
    pub const ALL: [Finger; FINGER_COUNT] = [Self::Thumb, Self::Index, Self::Middle, Self::Ring];

    /// 0 for the thumb .. 3 for the ring finger.
    pub fn index(self) -> usize {
        self as usize
    }

    /// Lower-case name (`thumb`, `index`, `middle`, `ring`).
    pub fn name(self) -> &'static str {
        match self {
            Self::Thumb => "thumb",
            Self::Index => "index",
            Self::Middle => "middle",
            Self::Ring => "ring",
        }
    }
}

/// The registration rules' numbers (manifest keys `reacquire_s`, `reacquire_radius`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RegistrationParams {
    /// A lifted finger may be re-identified for this long, s.
    pub reacquire_s: f64,
    /// ... within this distance of where it lifted, normalized surface units.
    pub reacquire_radius: f32,
}

impl Default for RegistrationParams {
    fn default() -> Self {
        Self {
            reacquire_s: 0.5,
            reacquire_radius: 0.15,
        }
    }
}

/// A registered finger that is touching.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Touch {
    pub finger: Finger,
    pub key: CursorKey,
    /// Normalized surface position, origin top left.
    pub x: f32,
    pub y: f32,
    /// The last non-zero velocity, normalized units per second (the
    /// tracker's, or from successive positions when it sends zero); `None`
    /// until the touch has moved.
    pub last_motion: Option<[f32; 2]>,
    /// When it was put down, ns.
    pub down_ns: u64,
    /// When its position was last set, ns.
    pub updated_ns: u64,
}

/// What happened to registration in one frame, in order.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RegEvent {
    /// The first finger came down on an open clutch: re-anchor.
    ClutchClosed,
    /// A finger was put down; `reacquired` if it got its identity back.
    Down { finger: Finger, reacquired: bool },
    /// A finger was lifted.
    Up { finger: Finger },
    /// The last finger was lifted: hold.
    ClutchOpened,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Slot {
    /// Never used, or lifted longer ago than the re-identification window.
    Free,
    Touching(Touch),
    Lifted {
        x: f32,
        y: f32,
        lifted_ns: u64,
    },
}

/// The registration state; feed it every applied frame.
#[derive(Debug, Clone)]
pub struct Registration {
    params: RegistrationParams,
    slots: [Slot; FINGER_COUNT],
    /// Touches that found no finger, until they lift.
    ignored: Vec<CursorKey>,
    ignored_total: u64,
    clutch_open: bool,
}

impl Registration {
    /// No finger registered, clutch open.
    pub fn new(params: RegistrationParams) -> Self {
        Self {
            params,
            slots: [Slot::Free; FINGER_COUNT],
            ignored: Vec::new(),
            ignored_total: 0,
            clutch_open: true,
        }
    }

    /// Applies one frame's cursor events; appends what changed to `out`.
    pub fn apply(&mut self, frame: &Frame, out: &mut Vec<RegEvent>) {
        let now = frame.now_ns;
        self.expire(now);
        let was_open = self.clutch_open;
        let mut closed_reported = false;
        for ev in &frame.events {
            match ev {
                CursorEvent::Removed(c) => {
                    if let Some(i) = self.ignored.iter().position(|k| *k == c.key) {
                        self.ignored.swap_remove(i);
                    } else if let Some(f) = self.finger_of(c.key) {
                        self.slots[f.index()] = Slot::Lifted {
                            x: c.x,
                            y: c.y,
                            lifted_ns: now,
                        };
                        out.push(RegEvent::Up { finger: f });
                    }
                }
                CursorEvent::Updated(c) => {
                    if let Some(f) = self.finger_of(c.key)
                        && let Slot::Touching(t) = &mut self.slots[f.index()]
                    {
                        let motion = motion(t, c.x, c.y, c.vx, c.vy, now);
                        t.last_motion = motion.or(t.last_motion);
                        (t.x, t.y, t.updated_ns) = (c.x, c.y, now);
                    }
                }
                CursorEvent::Added(c) => {
                    if self.finger_of(c.key).is_some() || self.ignored.contains(&c.key) {
                        continue;
                    }
                    let Some((finger, reacquired)) = self.assign(c.x, c.y, now) else {
                        self.ignored.push(c.key);
                        self.ignored_total += 1;
                        continue;
                    };
                    if was_open && !closed_reported {
                        out.push(RegEvent::ClutchClosed);
                        closed_reported = true;
                    }
                    let v = [c.vx, c.vy];
                    self.slots[finger.index()] = Slot::Touching(Touch {
                        finger,
                        key: c.key,
                        x: c.x,
                        y: c.y,
                        last_motion: (v != [0.0, 0.0]).then_some(v),
                        down_ns: now,
                        updated_ns: now,
                    });
                    out.push(RegEvent::Down { finger, reacquired });
                }
            }
        }
        let none_touching = self.touching().next().is_none();
        self.clutch_open = none_touching;
        // Removals come before additions in a frame, so a clutch closed in
        // this frame is still closed here.
        if self.clutch_open && !was_open {
            out.push(RegEvent::ClutchOpened);
        }
    }

    /// Lifted fingers past the re-identification window become free.
    fn expire(&mut self, now: u64) {
        let window = secs_to_ns(self.params.reacquire_s);
        for s in &mut self.slots {
            if let Slot::Lifted { lifted_ns, .. } = *s
                && now.saturating_sub(lifted_ns) > window
            {
                *s = Slot::Free;
            }
        }
    }

    /// The finger for a new touch at (x, y), and whether it was re-identified.
    fn assign(&self, x: f32, y: f32, now: u64) -> Option<(Finger, bool)> {
        let window = secs_to_ns(self.params.reacquire_s);
        let near = Finger::ALL
            .iter()
            .filter_map(|&f| match self.slots[f.index()] {
                Slot::Lifted {
                    x: lx,
                    y: ly,
                    lifted_ns,
                } if now.saturating_sub(lifted_ns) <= window => {
                    let d = (lx - x).hypot(ly - y);
                    (d <= self.params.reacquire_radius).then_some((f, d))
                }
                _ => None,
            })
            .min_by(|a, b| a.1.total_cmp(&b.1));
        if let Some((f, _)) = near {
            return Some((f, true));
        }
        if let Some(&f) = Finger::ALL
            .iter()
            .find(|f| self.slots[f.index()] == Slot::Free)
        {
            return Some((f, false));
        }
        Finger::ALL
            .iter()
            .filter_map(|&f| match self.slots[f.index()] {
                Slot::Lifted { lifted_ns, .. } => Some((f, lifted_ns)),
                _ => None,
            })
            .min_by_key(|&(_, t)| t)
            .map(|(f, _)| (f, false))
    }

    fn finger_of(&self, key: CursorKey) -> Option<Finger> {
        Finger::ALL
            .into_iter()
            .find(|f| matches!(self.slots[f.index()], Slot::Touching(t) if t.key == key))
    }

    /// The registered touches, thumb first.
    pub fn touching(&self) -> impl Iterator<Item = &Touch> {
        self.slots.iter().filter_map(|s| match s {
            Slot::Touching(t) => Some(t),
            _ => None,
        })
    }

    /// The touch of one finger, if it touches.
    pub fn touch(&self, finger: Finger) -> Option<&Touch> {
        match &self.slots[finger.index()] {
            Slot::Touching(t) => Some(t),
            _ => None,
        }
    }

    /// True when no finger touches (the robot holds).
    pub fn clutch_open(&self) -> bool {
        self.clutch_open
    }

    /// Touches ignored so far because every finger was taken.
    pub fn ignored_touches(&self) -> u64 {
        self.ignored_total
    }
}

/// The velocity of an update: the tracker's when it sent one, else from the
/// positions; `None` when the touch did not move.
fn motion(t: &Touch, x: f32, y: f32, vx: f32, vy: f32, now: u64) -> Option<[f32; 2]> {
    if vx != 0.0 || vy != 0.0 {
        return Some([vx, vy]);
    }
    let dt = now.saturating_sub(t.updated_ns) as f32 * 1e-9;
    let (dx, dy) = (x - t.x, y - t.y);
    (dt > 0.0 && (dx != 0.0 || dy != 0.0)).then(|| [dx / dt, dy / dt])
}

/// Seconds to nanoseconds, saturating (config values are checked finite).
pub(crate) fn secs_to_ns(s: f64) -> u64 {
    (s * 1e9).clamp(0.0, u64::MAX as f64) as u64
}

#[cfg(test)]
#[path = "registration_tests.rs"]
pub(crate) mod tests;
