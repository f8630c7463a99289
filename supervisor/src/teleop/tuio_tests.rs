//! Unit tests of the TUIO decoder: the reference client's rules and ours.

use rosc::{OscMessage, OscPacket, OscType};

use super::*;
use crate::teleop::builder::{
    SetArgs, accel_bundle, bundle, cursor_bundle, cursor_messages, encode,
};

const PAD: &str = "pad@10.0.0.2";

fn feed(dec: &mut TuioDecoder, datagram: &[u8]) -> Vec<Frame> {
    let mut frames = Vec::new();
    dec.feed(datagram, 1_000, &mut frames);
    frames
}

fn frame(dec: &mut TuioDecoder, source: Option<&str>, sets: &[SetArgs], fseq: i32) -> Vec<Frame> {
    let alive: Vec<i32> = sets.iter().map(|s| s.session).collect();
    feed(dec, &cursor_bundle(source, &alive, sets, fseq))
}

fn msg(args: Vec<OscType>) -> OscPacket {
    OscPacket::Message(OscMessage {
        addr: CURSOR_PROFILE.into(),
        args,
    })
}

fn xs(dec: &TuioDecoder) -> Vec<(i32, f32)> {
    let mut v: Vec<_> = dec.cursors().map(|c| (c.key.session, c.x)).collect();
    v.sort_by_key(|c| c.0);
    v
}

#[test]
fn a_frame_is_applied_at_its_fseq_not_before() {
    let mut dec = TuioDecoder::new();
    // The fseq comes in a bundle of its own, so neither names a source
    // (a `source` message speaks for its bundle only).
    let mut msgs = cursor_messages(None, &[1], &[SetArgs::at(1, 0.3, 0.4)], 1);
    let fseq = msgs.pop().unwrap();
    assert!(feed(&mut dec, &encode(&bundle(msgs))).is_empty());
    assert_eq!(dec.cursors().count(), 0, "buffered until fseq");
    let frames = feed(&mut dec, &encode(&bundle(vec![fseq])));
    assert_eq!(frames.len(), 1);
    assert!(matches!(frames[0].events[..], [CursorEvent::Added(c)] if c.x == 0.3 && c.y == 0.4));
    assert_eq!(frames[0].fseq, 1);
}

#[test]
fn a_cursor_that_drops_out_of_alive_is_removed_with_its_last_state() {
    let mut dec = TuioDecoder::new();
    frame(
        &mut dec,
        None,
        &[SetArgs::at(1, 0.1, 0.1), SetArgs::at(2, 0.9, 0.9)],
        1,
    );
    let f = feed(&mut dec, &cursor_bundle(None, &[2], &[], 2));
    assert!(
        matches!(f[0].events[..], [CursorEvent::Removed(c)] if c.key.session == 1 && c.x == 0.1)
    );
    assert_eq!(xs(&dec), vec![(2, 0.9)]);
}

#[test]
fn a_late_frame_is_dropped_and_counted() {
    let mut dec = TuioDecoder::new();
    frame(&mut dec, Some(PAD), &[SetArgs::at(1, 0.5, 0.5)], 10);
    assert!(frame(&mut dec, Some(PAD), &[SetArgs::at(1, 0.2, 0.5)], 9).is_empty());
    assert_eq!(dec.counters().late_frames, 1);
    assert_eq!(xs(&dec), vec![(1, 0.5)], "the late position is not applied");
    // The same fseq again is not late (the reference applies fseq >= current).
    assert_eq!(
        frame(&mut dec, Some(PAD), &[SetArgs::at(1, 0.6, 0.5)], 10).len(),
        1
    );
    assert_eq!(xs(&dec), vec![(1, 0.6)]);
}

#[test]
fn a_late_frame_does_not_leak_its_sets_into_the_next_frame() {
    let mut dec = TuioDecoder::new();
    frame(&mut dec, Some(PAD), &[SetArgs::at(1, 0.5, 0.5)], 10);
    frame(
        &mut dec,
        Some(PAD),
        &[SetArgs::at(1, 0.5, 0.5), SetArgs::at(2, 0.2, 0.2)],
        9,
    );
    // Frame 11 has only fseq: nothing of frame 9 may appear.
    feed(
        &mut dec,
        &encode(&bundle(vec![msg(vec![
            OscType::String("fseq".into()),
            OscType::Int(11),
        ])])),
    );
    assert_eq!(xs(&dec), vec![(1, 0.5)]);
}

#[test]
fn a_jump_back_of_more_than_100_is_a_restarted_tracker() {
    let mut dec = TuioDecoder::new();
    frame(&mut dec, Some(PAD), &[SetArgs::at(1, 0.5, 0.5)], 500);
    assert!(
        frame(&mut dec, Some(PAD), &[SetArgs::at(1, 0.4, 0.5)], 400).is_empty(),
        "100 back is late"
    );
    assert_eq!(
        frame(&mut dec, Some(PAD), &[SetArgs::at(1, 0.3, 0.5)], 399).len(),
        1
    );
    assert_eq!(dec.current_frame(SourceId(1)), Some(399));
    assert_eq!(xs(&dec), vec![(1, 0.3)]);
}

#[test]
fn fseq_minus_one_is_always_applied_and_leaves_the_counter() {
    let mut dec = TuioDecoder::new();
    frame(&mut dec, None, &[SetArgs::at(1, 0.5, 0.5)], 50);
    assert_eq!(
        frame(&mut dec, None, &[SetArgs::at(1, 0.1, 0.5)], -1).len(),
        1
    );
    assert_eq!(xs(&dec), vec![(1, 0.1)]);
    assert_eq!(dec.current_frame(SourceId(0)), Some(50));
    assert_eq!(
        frame(&mut dec, None, &[SetArgs::at(1, 0.2, 0.5)], -1).len(),
        1
    );
    assert!(frame(&mut dec, None, &[SetArgs::at(1, 0.9, 0.5)], 49).is_empty());
    assert_eq!(dec.counters().late_frames, 1);
}

#[test]
fn a_tracker_restarting_from_0_is_followed_at_once() {
    let mut dec = TuioDecoder::new();
    for f in 1..=40 {
        frame(&mut dec, Some(PAD), &[SetArgs::at(1, 0.5, 0.5)], f);
    }
    // Restart: 0, 1, 2 ... (fewer than 100 back, so only fseq 0 resets).
    for (f, x) in [(0, 0.1), (1, 0.2), (2, 0.3)] {
        assert_eq!(
            frame(&mut dec, Some(PAD), &[SetArgs::at(1, x, 0.5)], f).len(),
            1,
            "fseq {f}"
        );
    }
    assert_eq!(xs(&dec), vec![(1, 0.3)]);
    assert_eq!(dec.counters().late_frames, 0);
}

#[test]
fn two_sources_interleaved_neither_mix_nor_mark_each_other_late() {
    let mut dec = TuioDecoder::new();
    let (a, b) = ("a@10.0.0.2", "b@10.0.0.3");
    for i in 0..20 {
        // Source a counts from 1000, b from 1: b's frames are far "behind" a's.
        assert_eq!(
            frame(&mut dec, Some(a), &[SetArgs::at(1, 0.2, 0.5)], 1000 + i).len(),
            1
        );
        assert_eq!(
            frame(&mut dec, Some(b), &[SetArgs::at(1, 0.8, 0.5)], 1 + i).len(),
            1
        );
    }
    assert_eq!(dec.counters().late_frames, 0);
    let mut live: Vec<_> = dec
        .cursors()
        .map(|c| {
            (
                dec.source_name(c.key.source).unwrap().to_string(),
                c.key.session,
                c.x,
            )
        })
        .collect();
    live.sort_by(|p, q| p.0.cmp(&q.0));
    assert_eq!(live, vec![(a.to_string(), 1, 0.2), (b.to_string(), 1, 0.8)]);
    // b lifting its cursor 1 does not lift a's cursor 1.
    feed(&mut dec, &cursor_bundle(Some(b), &[], &[], 21));
    assert_eq!(dec.cursors().count(), 1);
    assert_eq!(dec.current_frame(SourceId(1)), Some(1019));
    assert_eq!(dec.current_frame(SourceId(2)), Some(21));
}

#[test]
fn bundles_without_a_source_message_belong_to_the_default_source() {
    let mut dec = TuioDecoder::new();
    frame(&mut dec, None, &[SetArgs::at(4, 0.5, 0.5)], 1);
    let c = dec.cursors().next().unwrap();
    assert_eq!(c.key.source, SourceId(0));
    assert_eq!(dec.source_name(SourceId(0)), Some(""));
}

#[test]
fn nested_bundles_are_followed() {
    let mut dec = TuioDecoder::new();
    let inner = bundle(cursor_messages(
        Some(PAD),
        &[3],
        &[SetArgs::at(3, 0.7, 0.1)],
        1,
    ));
    let outer = bundle(vec![bundle(vec![inner])]);
    assert_eq!(feed(&mut dec, &encode(&outer)).len(), 1);
    assert_eq!(xs(&dec), vec![(3, 0.7)]);
}

#[test]
fn nesting_beyond_the_limit_is_counted_not_followed() {
    let mut dec = TuioDecoder::new();
    let mut p = bundle(cursor_messages(None, &[3], &[SetArgs::at(3, 0.7, 0.1)], 1));
    for _ in 0..MAX_NESTING {
        p = bundle(vec![p]);
    }
    assert!(feed(&mut dec, &encode(&p)).is_empty());
    assert_eq!(dec.counters().too_deep, 1);
}

#[test]
fn garbage_packets_are_counted_per_reason_and_never_fatal() {
    let mut dec = TuioDecoder::new();
    feed(&mut dec, b"definitely not OSC");
    feed(&mut dec, &[]);
    let mut trailing = cursor_bundle(None, &[], &[], 1);
    trailing.extend_from_slice(b"xyz!");
    feed(&mut dec, &trailing);
    let weird = |addr: &str, args: Vec<OscType>| {
        encode(&bundle(vec![OscPacket::Message(OscMessage {
            addr: addr.into(),
            args,
        })]))
    };
    feed(
        &mut dec,
        &weird("/tuio/2Dobj", vec![OscType::String("alive".into())]),
    );
    feed(&mut dec, &weird("/midi/note", vec![OscType::Int(60)]));
    feed(&mut dec, &weird(CURSOR_PROFILE, vec![]));
    feed(
        &mut dec,
        &weird(CURSOR_PROFILE, vec![OscType::String("wiggle".into())]),
    );
    feed(
        &mut dec,
        &weird(
            CURSOR_PROFILE,
            vec![OscType::String("alive".into()), OscType::String("1".into())],
        ),
    );
    feed(
        &mut dec,
        &weird(
            CURSOR_PROFILE,
            vec![
                OscType::String("set".into()),
                OscType::Int(1),
                OscType::Float(0.5),
            ],
        ),
    );
    feed(
        &mut dec,
        &weird(
            CURSOR_PROFILE,
            vec![OscType::String("fseq".into()), OscType::Float(1.0)],
        ),
    );
    feed(
        &mut dec,
        &weird(
            ACCEL_ADDRESS,
            vec![OscType::Float(0.0), OscType::Float(0.0)],
        ),
    );
    feed(
        &mut dec,
        &weird(
            ACCEL_ADDRESS,
            vec![
                OscType::Float(0.0),
                OscType::Float(f32::NAN),
                OscType::Float(-1.0),
            ],
        ),
    );
    let c = *dec.counters();
    assert_eq!(c.not_osc, 3);
    assert_eq!(c.unknown_profile, 1);
    assert_eq!(c.unknown_address, 1);
    assert_eq!(c.unknown_command, 1);
    assert_eq!(c.bad_arguments, 5);
    assert_eq!(c.non_finite, 1);
    assert_eq!(c.dropped(), 12);
    // Still decoding.
    assert_eq!(
        frame(&mut dec, None, &[SetArgs::at(1, 0.5, 0.5)], 2).len(),
        1
    );
    assert_eq!(dec.cursors().count(), 1);
}

#[test]
fn a_bad_set_is_dropped_alone_and_the_cursor_keeps_its_position() {
    let mut dec = TuioDecoder::new();
    frame(
        &mut dec,
        None,
        &[SetArgs::at(1, 0.5, 0.5), SetArgs::at(2, 0.5, 0.5)],
        1,
    );
    let sets = [SetArgs::at(1, f32::NAN, 0.5), SetArgs::at(2, 0.6, 0.5)];
    assert_eq!(frame(&mut dec, None, &sets, 2).len(), 1);
    assert_eq!(xs(&dec), vec![(1, 0.5), (2, 0.6)]);
    assert_eq!(dec.counters().non_finite, 1);
    let sets = [SetArgs::at(1, 1.5, 0.5), SetArgs::at(2, 0.7, f32::INFINITY)];
    frame(&mut dec, None, &sets, 3);
    assert_eq!(xs(&dec), vec![(1, 0.5), (2, 0.6)]);
    assert_eq!(dec.counters().out_of_range, 1);
    assert_eq!(dec.counters().non_finite, 2);
}

#[test]
fn coordinates_just_outside_the_surface_are_clamped_and_counted() {
    let mut dec = TuioDecoder::new();
    frame(&mut dec, None, &[SetArgs::at(1, 1.03, -0.02)], 1);
    let c = dec.cursors().next().unwrap();
    assert_eq!((c.x, c.y), (1.0, 0.0));
    assert_eq!(dec.counters().clamped, 1);
    assert_eq!(
        dec.counters().dropped(),
        0,
        "a clamped set is used, not dropped"
    );
    // A new cursor whose only set is rejected is not added.
    frame(
        &mut dec,
        None,
        &[SetArgs::at(1, 0.5, 0.5), SetArgs::at(2, -0.5, 0.5)],
        2,
    );
    assert_eq!(xs(&dec), vec![(1, 0.5)]);
}

#[test]
fn a_set_for_a_session_not_alive_is_ignored() {
    let mut dec = TuioDecoder::new();
    let f = feed(
        &mut dec,
        &cursor_bundle(
            None,
            &[1],
            &[SetArgs::at(1, 0.1, 0.1), SetArgs::at(9, 0.9, 0.9)],
            1,
        ),
    );
    assert_eq!(f[0].events.len(), 1);
    assert_eq!(xs(&dec), vec![(1, 0.1)]);
}

#[test]
fn the_same_session_id_from_two_sources_is_two_cursors() {
    let mut dec = TuioDecoder::new();
    frame(&mut dec, Some("a@x"), &[SetArgs::at(5, 0.1, 0.5)], 1);
    frame(&mut dec, Some("b@y"), &[SetArgs::at(5, 0.9, 0.5)], 1);
    let keys: Vec<_> = dec.cursors().map(|c| c.key).collect();
    assert_eq!(keys.len(), 2);
    assert_ne!(keys[0], keys[1]);
}

#[test]
fn sources_beyond_the_limit_are_dropped_and_counted() {
    let mut dec = TuioDecoder::new();
    for i in 0..MAX_SOURCES + 3 {
        frame(
            &mut dec,
            Some(&format!("pad{i}@x")),
            &[SetArgs::at(1, 0.5, 0.5)],
            1,
        );
    }
    // The default source takes one slot; the first 15 named ones fit, and
    // nothing of the refused ones is applied to any other source.
    assert_eq!(dec.counters().too_many_sources, 4);
    assert_eq!(dec.cursors().count(), MAX_SOURCES - 1);
    assert_eq!(dec.frames_applied(), (MAX_SOURCES - 1) as u64);
}

/// One frame of `source` with `sets` (alive = their sessions) at `at_ns`.
fn frame_at(dec: &mut TuioDecoder, source: &str, sets: &[SetArgs], at_ns: u64) -> Vec<Frame> {
    let alive: Vec<i32> = sets.iter().map(|s| s.session).collect();
    let mut frames = Vec::new();
    dec.feed(
        &cursor_bundle(Some(source), &alive, sets, 1),
        at_ns,
        &mut frames,
    );
    frames
}

const S: u64 = 1_000_000_000;

#[test]
fn a_source_silent_past_the_timeout_gives_its_place_and_its_cursors_end() {
    let mut dec = TuioDecoder::with_source_timeout(2.0);
    // 15 named sources (the default source holds the 16th place), each
    // with a cursor; the first is heard last at 0 s, the others keep on.
    for i in 0..MAX_SOURCES - 1 {
        frame_at(
            &mut dec,
            &format!("spoof{i}@x"),
            &[SetArgs::at(1, 0.5, 0.5)],
            0,
        );
    }
    for i in 1..MAX_SOURCES - 1 {
        frame_at(
            &mut dec,
            &format!("spoof{i}@x"),
            &[SetArgs::at(1, 0.5, 0.5)],
            S,
        );
    }
    let tracker = [SetArgs::at(7, 0.2, 0.3)];
    // Within the timeout every place holds a live cursor: refused.
    assert!(frame_at(&mut dec, "pad@10.0.0.2", &tracker, 19 * S / 10).is_empty());
    assert_eq!(dec.counters().too_many_sources, 1);
    // Past it, the silent source is forgotten: its cursor ends first, then
    // the tracker's frame applies in the same datagram.
    let frames = frame_at(&mut dec, "pad@10.0.0.2", &tracker, 21 * S / 10);
    assert_eq!(frames.len(), 2, "{frames:?}");
    assert!(matches!(frames[0].events[..], [CursorEvent::Removed(c)] if c.key.session == 1));
    assert!(matches!(frames[1].events[..], [CursorEvent::Added(c)] if c.key.session == 7));
    assert_eq!(
        frames[0].source, frames[1].source,
        "the tracker took the freed place"
    );
    assert_eq!(dec.source_name(frames[1].source), Some("pad@10.0.0.2"));
    assert_eq!(dec.sources_forgotten(), 1);
    assert_eq!(dec.cursors().count(), MAX_SOURCES - 1);
}

#[test]
fn sources_holding_no_cursor_never_lock_a_tracker_out() {
    let mut dec = TuioDecoder::with_source_timeout(2.0);
    // 64 sources each sending one datagram (a source, an empty alive, an
    // fseq), as a probe or a stranger's flood would, all at once.
    for i in 0..64 {
        frame_at(&mut dec, &format!("spoof{i}@x"), &[], 1_000 + i);
    }
    assert_eq!(
        dec.counters().too_many_sources,
        0,
        "each took a cursor-less place"
    );
    // A real tracker right after, with no time passing, gets a place.
    let frames = frame_at(&mut dec, "pad@10.0.0.2", &[SetArgs::at(7, 0.2, 0.3)], 1_100);
    assert!(
        matches!(frames[..], [ref f] if matches!(f.events[..], [CursorEvent::Added(_)])),
        "{frames:?}"
    );
    // And keeps it while it holds a cursor: 64 more sources do not take it.
    for i in 64..128 {
        frame_at(&mut dec, &format!("spoof{i}@x"), &[], 1_200 + i);
    }
    assert!(dec.cursors().any(|c| c.key.session == 7));
    let pad = dec
        .cursors()
        .find(|c| c.key.session == 7)
        .map(|c| c.key.source);
    assert_eq!(pad.and_then(|s| dec.source_name(s)), Some("pad@10.0.0.2"));
}

#[test]
fn accel_updates_the_attitude_at_once() {
    let mut dec = TuioDecoder::new();
    assert_eq!(dec.attitude(), None);
    let mut frames = Vec::new();
    dec.feed(&accel_bundle([0.1, -0.5, -0.8]), 42, &mut frames);
    assert!(frames.is_empty());
    assert_eq!(
        dec.attitude(),
        Some(Attitude {
            g: [0.1, -0.5, -0.8],
            received_ns: 42
        })
    );
    // Integers and doubles are accepted too.
    let m = OscPacket::Message(OscMessage {
        addr: ACCEL_ADDRESS.into(),
        args: vec![OscType::Int(0), OscType::Double(0.0), OscType::Int(-1)],
    });
    dec.feed(&encode(&m), 43, &mut frames);
    assert_eq!(dec.attitude().unwrap().g, [0.0, 0.0, -1.0]);
}

#[test]
fn velocities_and_acceleration_are_passed_through() {
    let mut dec = TuioDecoder::new();
    let s = SetArgs {
        accel: 2.5,
        ..SetArgs::at(1, 0.5, 0.5).moving(0.25, -0.75)
    };
    frame(&mut dec, None, &[s], 1);
    let c = dec.cursors().next().unwrap();
    assert_eq!(
        (c.vx, c.vy, c.accel, c.updated_ns),
        (0.25, -0.75, 2.5, 1_000)
    );
}

mod properties {
    use proptest::prelude::*;

    use super::*;

    fn any_set() -> impl Strategy<Value = SetArgs> {
        let coord = prop_oneof![
            8 => 0.0f32..=1.0,
            1 => -0.2f32..1.2,
            1 => Just(f32::NAN),
        ];
        (0i32..6, coord.clone(), coord, -2.0f32..2.0)
            .prop_map(|(s, x, y, v)| SetArgs::at(s, x, y).moving(v, -v))
    }

    fn any_frame() -> impl Strategy<Value = (Option<&'static str>, Vec<i32>, Vec<SetArgs>, i32)> {
        (
            prop_oneof![Just(None), Just(Some("a@x")), Just(Some("b@y"))],
            proptest::collection::vec(0i32..6, 0..5),
            proptest::collection::vec(any_set(), 0..5),
            -1i32..300,
        )
    }

    proptest! {
        #[test]
        fn arbitrary_bytes_never_panic_and_are_counted(data in proptest::collection::vec(any::<u8>(), 0..256)) {
            let mut dec = TuioDecoder::new();
            let mut frames = Vec::new();
            dec.feed(&data, 0, &mut frames);
            prop_assert!(frames.len() <= 1);
            prop_assert_eq!(dec.cursors().count(), frames.first().map_or(0, |f| f.events.len()));
        }

        #[test]
        fn live_cursors_are_always_on_the_surface_and_alive(frames in proptest::collection::vec(any_frame(), 1..40)) {
            let mut dec = TuioDecoder::new();
            let mut out = Vec::new();
            for (src, alive, sets, fseq) in &frames {
                out.clear();
                dec.feed(&cursor_bundle(*src, alive, sets, *fseq), 0, &mut out);
                for f in &out {
                    // After an applied frame its source's cursors are all in its alive list.
                    for c in dec.cursors().filter(|c| c.key.source == f.source) {
                        prop_assert!(alive.contains(&c.key.session), "{c:?} not in {alive:?}");
                    }
                }
            }
            for c in dec.cursors() {
                prop_assert!((0.0..=1.0).contains(&c.x) && (0.0..=1.0).contains(&c.y), "{c:?}");
                prop_assert!(c.vx.is_finite() && c.vy.is_finite());
            }
        }
    }
}
