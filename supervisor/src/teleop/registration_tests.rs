//! Unit tests of finger registration, driven through the decoder with
//! synthesised frames.

use super::*;
use crate::teleop::builder::{SetArgs, cursor_bundle};
use crate::teleop::tuio::TuioDecoder;

/// A surface: frames of the given live touches at given times.
pub(crate) struct Pad {
    pub dec: TuioDecoder,
    pub reg: Registration,
    fseq: i32,
}

impl Pad {
    pub fn new() -> Self {
        Self {
            dec: TuioDecoder::new(),
            reg: Registration::new(RegistrationParams::default()),
            fseq: 0,
        }
    }

    /// One frame at `t_ms` with exactly these touches `(session, x, y)`.
    pub fn frame(&mut self, t_ms: u64, touches: &[(i32, f32, f32)]) -> Vec<RegEvent> {
        self.fseq += 1;
        let sets: Vec<_> = touches
            .iter()
            .map(|&(s, x, y)| SetArgs::at(s, x, y))
            .collect();
        let alive: Vec<_> = touches.iter().map(|t| t.0).collect();
        let mut frames = Vec::new();
        self.dec.feed(
            &cursor_bundle(Some("pad@t"), &alive, &sets, self.fseq),
            t_ms * 1_000_000,
            &mut frames,
        );
        let mut out = Vec::new();
        for f in &frames {
            self.reg.apply(f, &mut out);
        }
        out
    }

    pub fn finger_of(&self, session: i32) -> Option<Finger> {
        self.reg
            .touching()
            .find(|t| t.key.session == session)
            .map(|t| t.finger)
    }
}

#[test]
fn touches_placed_in_order_are_thumb_index_middle_ring() {
    let mut p = Pad::new();
    let ev = p.frame(0, &[(10, 0.2, 0.8)]);
    assert_eq!(
        ev,
        vec![
            RegEvent::ClutchClosed,
            RegEvent::Down {
                finger: Finger::Thumb,
                reacquired: false
            }
        ]
    );
    p.frame(10, &[(10, 0.2, 0.8), (11, 0.4, 0.3)]);
    p.frame(20, &[(10, 0.2, 0.8), (11, 0.4, 0.3), (12, 0.5, 0.3)]);
    p.frame(
        30,
        &[
            (10, 0.2, 0.8),
            (11, 0.4, 0.3),
            (12, 0.5, 0.3),
            (13, 0.6, 0.3),
        ],
    );
    let fingers: Vec<_> = [10, 11, 12, 13].map(|s| p.finger_of(s).unwrap()).into();
    assert_eq!(fingers, Finger::ALL.to_vec());
}

#[test]
fn a_fifth_touch_is_ignored_counted_and_stays_ignored() {
    let mut p = Pad::new();
    let four = [(1, 0.1, 0.5), (2, 0.3, 0.5), (3, 0.5, 0.5), (4, 0.7, 0.5)];
    p.frame(0, &four);
    let mut five = four.to_vec();
    five.push((5, 0.9, 0.5));
    assert!(p.frame(10, &five).is_empty());
    assert_eq!(p.reg.ignored_touches(), 1);
    assert_eq!(p.finger_of(5), None);
    // The ring finger lifts; the ignored touch does not take it over.
    let ev = p.frame(
        20,
        &[(1, 0.1, 0.5), (2, 0.3, 0.5), (3, 0.5, 0.5), (5, 0.9, 0.5)],
    );
    assert_eq!(
        ev,
        vec![RegEvent::Up {
            finger: Finger::Ring
        }]
    );
    assert_eq!(p.finger_of(5), None);
    // A new touch does.
    p.frame(
        30,
        &[
            (1, 0.1, 0.5),
            (2, 0.3, 0.5),
            (3, 0.5, 0.5),
            (5, 0.9, 0.5),
            (6, 0.7, 0.5),
        ],
    );
    assert_eq!(p.finger_of(6), Some(Finger::Ring));
}

#[test]
fn a_finger_put_back_soon_and_near_gets_its_identity_back() {
    let mut p = Pad::new();
    p.frame(0, &[(1, 0.2, 0.5), (2, 0.4, 0.5), (3, 0.6, 0.5)]);
    // The index lifts; 300 ms later a new session lands 0.1 away.
    p.frame(100, &[(1, 0.2, 0.5), (3, 0.6, 0.5)]);
    let ev = p.frame(400, &[(1, 0.2, 0.5), (3, 0.6, 0.5), (7, 0.45, 0.58)]);
    assert_eq!(
        ev,
        vec![RegEvent::Down {
            finger: Finger::Index,
            reacquired: true
        }]
    );
    assert_eq!(p.finger_of(7), Some(Finger::Index));
}

#[test]
fn the_nearest_recently_lifted_finger_is_the_one_reidentified() {
    let mut p = Pad::new();
    p.frame(0, &[(1, 0.2, 0.5), (2, 0.3, 0.5), (3, 0.8, 0.5)]);
    p.frame(10, &[(3, 0.8, 0.5)]);
    // Both thumb (0.2) and index (0.3) are within reach of 0.28: index is nearer.
    p.frame(100, &[(3, 0.8, 0.5), (8, 0.28, 0.5)]);
    assert_eq!(p.finger_of(8), Some(Finger::Index));
}

#[test]
fn a_finger_put_back_too_late_is_registered_afresh() {
    let mut p = Pad::new();
    p.frame(0, &[(1, 0.2, 0.5), (2, 0.4, 0.5), (3, 0.6, 0.5)]);
    p.frame(100, &[(1, 0.2, 0.5), (3, 0.6, 0.5)]);
    // 0.6 s later, at the same place: the window (0.5 s) has passed, and the
    // index is the first free finger again, but not re-identified.
    let ev = p.frame(700, &[(1, 0.2, 0.5), (3, 0.6, 0.5), (9, 0.4, 0.5)]);
    assert_eq!(
        ev,
        vec![RegEvent::Down {
            finger: Finger::Index,
            reacquired: false
        }]
    );
}

#[test]
fn a_touch_far_from_a_recently_lifted_finger_takes_the_first_free_one() {
    let mut p = Pad::new();
    p.frame(0, &[(1, 0.2, 0.5), (2, 0.4, 0.5)]);
    p.frame(10, &[(2, 0.4, 0.5)]);
    // The thumb lifted 40 ms ago at 0.2; a touch at 0.9 is far: the middle
    // finger (free) is assigned, the thumb stays reserved.
    p.frame(50, &[(2, 0.4, 0.5), (3, 0.9, 0.5)]);
    assert_eq!(p.finger_of(3), Some(Finger::Middle));
    p.frame(60, &[(2, 0.4, 0.5), (3, 0.9, 0.5), (4, 0.21, 0.5)]);
    assert_eq!(p.finger_of(4), Some(Finger::Thumb));
}

#[test]
fn with_no_finger_free_a_far_touch_takes_the_one_lifted_earliest() {
    let mut p = Pad::new();
    let four = [(1, 0.1, 0.5), (2, 0.3, 0.5), (3, 0.5, 0.5), (4, 0.7, 0.5)];
    p.frame(0, &four);
    p.frame(10, &four[1..]); // thumb lifts
    p.frame(20, &four[2..]); // index lifts
    p.frame(30, &[four[2], four[3], (5, 0.9, 0.1)]);
    assert_eq!(p.finger_of(5), Some(Finger::Thumb));
}

#[test]
fn crossing_touches_keep_their_identities() {
    let mut p = Pad::new();
    p.frame(0, &[(1, 0.2, 0.5)]);
    p.frame(10, &[(1, 0.2, 0.5), (2, 0.8, 0.5)]);
    for i in 0..=60 {
        let u = i as f32 / 60.0;
        let (a, b) = (0.2 + 0.6 * u, 0.8 - 0.6 * u);
        assert!(p.frame(20 + 10 * i, &[(1, a, 0.5), (2, b, 0.5)]).is_empty());
    }
    // Now session 1 is at 0.8 and session 2 at 0.2: still thumb and index.
    assert_eq!(p.finger_of(1), Some(Finger::Thumb));
    assert_eq!(p.finger_of(2), Some(Finger::Index));
    assert_eq!(p.reg.touch(Finger::Thumb).unwrap().x, 0.8);
}

#[test]
fn lifting_every_finger_opens_the_clutch_and_the_next_touch_closes_it() {
    let mut p = Pad::new();
    assert!(p.reg.clutch_open(), "no finger yet: holding");
    p.frame(0, &[(1, 0.2, 0.5), (2, 0.4, 0.5)]);
    assert!(!p.reg.clutch_open());
    assert_eq!(
        p.frame(10, &[(2, 0.4, 0.5)]),
        vec![RegEvent::Up {
            finger: Finger::Thumb
        }]
    );
    let ev = p.frame(20, &[]);
    assert_eq!(
        ev,
        vec![
            RegEvent::Up {
                finger: Finger::Index
            },
            RegEvent::ClutchOpened
        ]
    );
    assert!(p.reg.clutch_open());
    assert!(p.frame(30, &[]).is_empty());
    let ev = p.frame(40, &[(3, 0.41, 0.5), (4, 0.2, 0.5)]);
    assert_eq!(ev[0], RegEvent::ClutchClosed);
    assert_eq!(
        p.finger_of(3),
        Some(Finger::Index),
        "re-identified within 0.5 s"
    );
    assert_eq!(p.finger_of(4), Some(Finger::Thumb));
}

#[test]
fn the_last_non_zero_velocity_is_kept_when_a_touch_stops() {
    let mut p = Pad::new();
    p.frame(0, &[(1, 0.5, 0.5)]);
    assert_eq!(p.reg.touch(Finger::Thumb).unwrap().last_motion, None);
    p.frame(100, &[(1, 0.6, 0.5)]);
    let m = p.reg.touch(Finger::Thumb).unwrap().last_motion.unwrap();
    assert!((m[0] - 1.0).abs() < 1e-3 && m[1].abs() < 1e-6, "{m:?}");
    p.frame(200, &[(1, 0.6, 0.5)]);
    assert_eq!(p.reg.touch(Finger::Thumb).unwrap().last_motion, Some(m));
}

mod properties {
    use proptest::prelude::*;

    use super::*;

    proptest! {
        /// Whatever touches come and go, a session keeps its finger while it
        /// touches, no finger has two sessions, and the clutch is open
        /// exactly when no finger touches.
        #[test]
        fn identity_follows_the_session_while_it_touches(
            frames in proptest::collection::vec(
                proptest::collection::btree_map(0i32..7, (0.0f32..=1.0, 0.0f32..=1.0), 0..6),
                1..60,
            ),
            gaps_ms in proptest::collection::vec(1u64..400, 60),
        ) {
            let mut p = Pad::new();
            let mut t = 0;
            let mut seen: std::collections::BTreeMap<i32, Finger> = Default::default();
            for (i, touches) in frames.iter().enumerate() {
                t += gaps_ms[i];
                let list: Vec<_> = touches.iter().map(|(&s, &(x, y))| (s, x, y)).collect();
                p.frame(t, &list);
                let mut fingers = Vec::new();
                for touch in p.reg.touching() {
                    let s = touch.key.session;
                    if let Some(f) = seen.get(&s) {
                        prop_assert_eq!(*f, touch.finger, "session {} changed finger", s);
                    }
                    seen.insert(s, touch.finger);
                    fingers.push(touch.finger);
                }
                // Sessions no longer touching may come back as new touches.
                seen.retain(|s, _| touches.contains_key(s));
                let n = fingers.len();
                fingers.dedup();
                prop_assert_eq!(fingers.len(), n);
                prop_assert_eq!(p.reg.clutch_open(), n == 0);
                prop_assert!(n <= touches.len().min(FINGER_COUNT));
            }
        }
    }
}
