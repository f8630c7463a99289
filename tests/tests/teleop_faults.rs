//! Faults at the mapper's input, through the `dexctl teleop` binary on the
//! emulated set (`dexctl up`), judged by the mapper's per-cycle JSON (its
//! `tuio` member: frames applied, bad input per reason, each source's
//! fseq, the cursor each registered finger follows) and by `hand/state`:
//!
//! - garbage datagrams (random bytes, truncated OSC, wrong argument types,
//!   addresses that are not TUIO's) between the frames of a valid trace:
//!   the mapper keeps running, counts each exactly where it belongs, and
//!   the valid trace still moves the hand;
//! - a tracker whose fseq restarts mid-session, from 0 and (once it has
//!   counted past 100 again, the jump-back rule's bound) from 1: its new
//!   frames are applied, none dropped as late, and keep driving the hand;
//! - two trackers at once, one counting its fseq from 50 and one from 1
//!   (within 100 of each other, so a shared frame counter would drop the
//!   low one's frames as late): neither marks the other's late, the same
//!   session ids in both stay different fingers, five touches register
//!   four fingers, and the hand moves.

mod teleop_support;

use dex_tests::{EmulatedSet, wait_until};
use rosc::{OscMessage, OscPacket, OscType};
use std::time::Duration;
use supervisor::teleop::builder::{SetArgs, Stroke, TraceBuilder, cursor_bundle, encode};
use supervisor::teleop::trace::{TraceRecord, replay};
use teleop_support::{HandWatch, Teleop, change, counter, fingers, source_fseq, surface_of_tips};

/// Thumb and index where the default region maps the hand's own tips.
const THUMB_AT: [f32; 2] = [0.61, 0.55];
const INDEX_AT: [f32; 2] = [0.46, 0.61];
const THUMB: usize = 0;
const INDEX: usize = 1;
const MIDDLE: usize = 2;
const MS: u64 = 1_000_000;

fn message(addr: &str, args: Vec<OscType>) -> Vec<u8> {
    encode(&OscPacket::Message(OscMessage {
        addr: addr.to_string(),
        args,
    }))
}

fn s(v: &str) -> OscType {
    OscType::String(v.to_string())
}

/// A small deterministic generator (xorshift64), so a failure repeats.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0
    }
}

/// The garbage sent, per counter it must land in.
#[derive(Debug, Default)]
struct Sent {
    not_osc: u64,
    bad_arguments: u64,
    unknown_address: u64,
    unknown_profile: u64,
    unknown_command: u64,
}

impl Sent {
    fn total(&self) -> u64 {
        self.not_osc
            + self.bad_arguments
            + self.unknown_address
            + self.unknown_profile
            + self.unknown_command
    }
}

/// Garbage datagram number `k` (next to `valid`, a frame of the trace),
/// counted in `sent` where the decoder must count it.
fn garbage(k: u64, valid: &[u8], rng: &mut Rng, sent: &mut Sent) -> Vec<u8> {
    match k % 8 {
        // Random bytes: neither '/' (a message) nor '#' (a bundle) first.
        0 => {
            sent.not_osc += 1;
            let len = 1 + (rng.next() % 200) as usize;
            let mut b: Vec<u8> = (0..len).map(|_| rng.next() as u8).collect();
            if b[0] == b'/' || b[0] == b'#' {
                b[0] = 0xff;
            }
            b
        }
        // A valid frame cut short (its last element, the fseq, incomplete).
        1 => {
            sent.not_osc += 1;
            valid[..valid.len() - 5].to_vec()
        }
        // Wrong argument types.
        2 => {
            sent.bad_arguments += 1;
            message(
                "/tuio/2Dcur",
                vec![
                    s("set"),
                    s("seven"),
                    OscType::Float(0.5),
                    OscType::Float(0.5),
                    OscType::Float(0.0),
                    OscType::Float(0.0),
                    OscType::Float(0.0),
                ],
            )
        }
        3 => {
            sent.bad_arguments += 1;
            message("/tuio/2Dcur", vec![s("fseq"), OscType::Float(3.5)])
        }
        4 => {
            sent.bad_arguments += 1;
            message("/tuio/2Dcur", vec![OscType::Int(5)])
        }
        // Addresses and commands that are not TUIO cursors'.
        5 => {
            sent.unknown_address += 1;
            message("/foo/bar", vec![OscType::Int(1)])
        }
        6 => {
            sent.unknown_profile += 1;
            message("/tuio/2Dobj", vec![s("alive")])
        }
        _ => {
            sent.unknown_command += 1;
            message("/tuio/2Dcur", vec![s("frobnicate"), OscType::Int(1)])
        }
    }
}

/// Thumb still, the index sliding right by a tenth of the surface over a
/// second, from `source`, one frame per 10 ms.
fn slide_trace(source: &str) -> Vec<TraceRecord> {
    TraceBuilder::new(source)
        .stroke(
            Stroke::new(1)
                .at(0.0, THUMB_AT[0], THUMB_AT[1])
                .hold_until(2.0),
        )
        .stroke(
            Stroke::new(2)
                .at(0.1, INDEX_AT[0], INDEX_AT[1])
                .hold_until(0.4)
                .at(1.4, INDEX_AT[0] + 0.1, INDEX_AT[1])
                .hold_until(2.0),
        )
        .tail(0.0)
        .build()
}

#[test]
fn garbage_between_valid_frames_is_counted_and_dropped_and_the_trace_still_moves_the_hand() {
    let set = EmulatedSet::up("tfgarb", "models/worlds/default.toml");
    let dir = tempfile::tempdir().expect("tmp");
    let mut teleop = Teleop::start(&set, dir.path());
    let mut hand = HandWatch::open(&set.prefix);
    let before = hand.joints(INDEX);

    let valid = slide_trace("test@127.0.0.1");
    let mut rng = Rng(0x9e37_79b9_7f4a_7c15);
    let mut sent = Sent::default();
    let mut records = Vec::new();
    for (k, r) in valid.iter().enumerate() {
        records.push(TraceRecord {
            t_ns: r.t_ns,
            datagram: r.datagram.clone(),
        });
        let bad = garbage(k as u64, &r.datagram, &mut rng, &mut sent);
        records.push(TraceRecord {
            t_ns: r.t_ns + 5 * MS,
            datagram: bad,
        });
    }
    replay(&records, teleop.addr).expect("replay");
    let frames = valid.len() as u64;
    assert!(
        wait_until(Duration::from_secs(30), || teleop.last().is_some_and(|l| {
            l["tuio"]["frames"].as_u64() == Some(frames)
                && l["tuio"]["dropped"].as_u64() == Some(sent.total())
        })),
        "the mapper did not account for {frames} frames and {} bad datagrams: {}",
        sent.total(),
        teleop
            .last()
            .map_or("no line".into(), |l| l["tuio"].to_string())
    );
    assert!(
        teleop.running(),
        "the mapper stopped: {}",
        teleop.proc.stderr()
    );
    // Still cycling after the garbage (holding: no more frames come).
    let n = teleop.lines().len();
    assert!(
        wait_until(Duration::from_secs(3), || teleop.lines().len() > n + 10),
        "the mapper stopped cycling"
    );
    std::thread::sleep(Duration::from_millis(300));
    let after = hand.joints(INDEX);
    let (lines, stderr) = teleop.stop();

    let last = lines.last().expect("lines");
    assert_eq!(counter(last, "not_osc"), sent.not_osc, "{}", last["tuio"]);
    assert_eq!(counter(last, "bad_arguments"), sent.bad_arguments);
    assert_eq!(counter(last, "unknown_address"), sent.unknown_address);
    assert_eq!(counter(last, "unknown_profile"), sent.unknown_profile);
    assert_eq!(counter(last, "unknown_command"), sent.unknown_command);
    assert_eq!(counter(last, "late_frames"), 0);
    assert!(
        stderr.contains(&format!("{} bad packets dropped", sent.total())),
        "the summary does not count the bad packets: {stderr}"
    );
    let moved = lines.iter().filter(|l| l["moved"] == true).count();
    assert!(moved > 50, "{moved} cycles moved of {}", lines.len());
    let c = change(before, after);
    assert!(
        c > 0.02,
        "index joints moved {c} rad: {before:?} -> {after:?}"
    );
}

/// One frame of `source` at `fseq`: the thumb alone at surface x `x`. (One
/// finger: with the index down too, the IK's nullspace motion soon turns
/// it into the middle finger and the mapper holds on that collision.)
fn thumb_at(source: &str, fseq: i32, x: f32) -> Vec<u8> {
    cursor_bundle(Some(source), &[1], &[SetArgs::at(1, x, THUMB_AT[1])], fseq)
}

#[test]
fn a_tracker_restarting_its_fseq_from_0_and_from_1_keeps_driving_the_hand() {
    const SRC: &str = "restarting@127.0.0.1";
    // Three phases: fseq 1..=50; a restart from 0, 0..=109; a restart from
    // 1, 1..=50 (a jump back of 108 > 100). The thumb slides on throughout
    // (12 % of the surface, 3.6 cm, over the 2.1 s).
    const PHASES: [(i32, u64); 3] = [(1, 50), (0, 110), (1, 50)];
    let total: u64 = PHASES.iter().map(|p| p.1).sum();
    let set = EmulatedSet::up("tfseq", "models/worlds/default.toml");
    let dir = tempfile::tempdir().expect("tmp");
    let teleop = Teleop::start(&set, dir.path());
    let mut hand = HandWatch::open(&set.prefix);
    let mut desired = vec![hand.desired(THUMB)];
    let mut k = 0u64;
    let mut applied = 0u64;
    for (p, &(from, n)) in PHASES.iter().enumerate() {
        let records: Vec<TraceRecord> = (0..n)
            .map(|i| {
                let x = THUMB_AT[0] + 0.12 * (k + i) as f32 / total as f32;
                TraceRecord {
                    t_ns: i * 10 * MS,
                    datagram: thumb_at(SRC, from + i as i32, x),
                }
            })
            .collect();
        k += n;
        replay(&records, teleop.addr).expect("replay");
        applied += n;
        if let Err(tuio) = teleop.wait_frames(applied) {
            panic!("phase {p}: the mapper applied {tuio} frames, not {applied}");
        }
        desired.push(hand.desired(THUMB));
    }
    let (lines, _) = teleop.stop();
    let last = lines.last().expect("lines");
    assert_eq!(counter(last, "late_frames"), 0, "{}", last["tuio"]);
    assert_eq!(source_fseq(last, SRC), Some(50));
    // The thumb's cursor where the last frame put it.
    let at = &last["tuio"]["fingers"][0]["at"];
    let want = [
        THUMB_AT[0] + 0.12 * (total - 1) as f32 / total as f32,
        THUMB_AT[1],
    ];
    for (k, w) in want.iter().enumerate() {
        let got = at[k].as_f64().unwrap_or(f64::NAN);
        assert!(
            (got - f64::from(*w)).abs() < 1e-6,
            "the thumb at {at}, sent {want:?}"
        );
    }
    // Each phase moved the commanded thumb tip, and the hand's commanded
    // thumb joints followed in each.
    let tip = |l: &serde_json::Value| [0, 1].map(|k| l["tips_m"][THUMB][k].as_f64().expect("tip"));
    let mut end = 0u64;
    for (p, &(_, n)) in PHASES.iter().enumerate() {
        let range = end + 1..=end + n;
        end += n;
        let moved: Vec<&serde_json::Value> = lines
            .iter()
            .filter(|l| l["moved"] == true)
            .filter(|l| {
                l["tuio"]["frames"]
                    .as_u64()
                    .is_some_and(|f| range.contains(&f))
            })
            .collect();
        assert!(
            moved.len() as u64 > n * 4 / 10,
            "phase {p}: {} cycles moved of {n} frames",
            moved.len()
        );
        let (a, b) = (tip(moved[0]), tip(moved[moved.len() - 1]));
        let travel = ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt();
        assert!(travel > 0.002, "phase {p}: the thumb tip moved {travel} m");
        let c = change(desired[p], desired[p + 1]);
        assert!(
            c > 0.005,
            "phase {p}: the hand's thumb target moved {c} rad"
        );
    }
}

#[test]
fn two_trackers_at_once_neither_mix_nor_mark_each_others_frames_late() {
    const A: &str = "padA@127.0.0.1";
    const B: &str = "padB@127.0.0.1";
    let set = EmulatedSet::up("tftwo", "models/worlds/default.toml");
    let dir = tempfile::tempdir().expect("tmp");
    let teleop = Teleop::start(&set, dir.path());
    let mut hand = HandWatch::open(&set.prefix);
    let tips = surface_of_tips(&teleop.last().expect("a line"));
    let (index0, middle0) = (hand.desired(INDEX), hand.desired(MIDDLE));
    // A: the thumb (session 1) from 0 s, the index (session 2) from 0.1 s.
    // B: the middle (session 1, as A's thumb) and ring (session 2) from
    // 0.2 s, a fifth touch (session 3) from 0.3 s, which finds no finger.
    // From 0.5 s to 1.5 s A's index and B's middle slide right by 8 % of
    // the surface; until 2.5 s all stay.
    let a = TraceBuilder::new(A)
        .stroke(
            Stroke::new(1)
                .at(0.0, tips[0][0], tips[0][1])
                .hold_until(2.5),
        )
        .stroke(
            Stroke::new(2)
                .at(0.1, tips[1][0], tips[1][1])
                .hold_until(0.5)
                .at(1.5, tips[1][0] + 0.08, tips[1][1])
                .hold_until(2.5),
        )
        .tail(0.0)
        .build();
    let b = TraceBuilder::new(B)
        .stroke(
            Stroke::new(1)
                .at(0.2, tips[2][0], tips[2][1])
                .hold_until(0.5)
                .at(1.5, tips[2][0] + 0.08, tips[2][1])
                .hold_until(2.5),
        )
        .stroke(
            Stroke::new(2)
                .at(0.2, tips[3][0], tips[3][1])
                .hold_until(2.5),
        )
        .stroke(Stroke::new(3).at(0.3, 0.2, 0.2).hold_until(2.5))
        .tail(0.0)
        .build();
    // A counts its fseq from 50, B from 1; A's frame, then B's 5 ms later.
    // (The mapper may lag on a loaded machine: the waits below are long.)
    let from_a = 50;
    let records_of = |trace: &[TraceRecord], shift: i32, offset_ns: u64| -> Vec<TraceRecord> {
        trace
            .iter()
            .enumerate()
            .map(|(k, r)| {
                // Rebuild the frame's bundle with the shifted fseq: the
                // builder numbers from 1.
                let fseq = k as i32 + 1 + shift;
                TraceRecord {
                    t_ns: r.t_ns + offset_ns,
                    datagram: with_fseq(&r.datagram, fseq),
                }
            })
            .collect()
    };
    let mut records = records_of(&a, from_a - 1, 0);
    records.extend(records_of(&b, 0, 5 * MS));
    records.sort_by_key(|r| r.t_ns);
    replay(&records, teleop.addr).expect("replay");
    let total = records.len() as u64;
    if let Err(tuio) = teleop.wait_frames(total) {
        panic!("the mapper applied {tuio} of {total} frames");
    }
    let last = teleop.last().expect("a line");
    let (index1, middle1) = (hand.desired(INDEX), hand.desired(MIDDLE));
    let (lines, _) = teleop.stop();

    assert_eq!(counter(&last, "late_frames"), 0, "{}", last["tuio"]);
    assert_eq!(
        source_fseq(&last, A),
        Some(i64::from(from_a) + a.len() as i64 - 1)
    );
    assert_eq!(source_fseq(&last, B), Some(b.len() as i64));
    let mut got = fingers(&last);
    got.sort();
    let want = [
        ("index", A, 2),
        ("middle", B, 1),
        ("ring", B, 2),
        ("thumb", A, 1),
    ]
    .map(|(f, s, n)| (f.to_string(), s.to_string(), n));
    assert_eq!(got, want, "fingers as registered");
    let moved = lines.iter().filter(|l| l["moved"] == true).count();
    assert!(moved > 50, "{moved} cycles moved of {}", lines.len());
    let (ci, cm) = (change(index0, index1), change(middle0, middle1));
    assert!(ci > 0.01, "the hand's index target moved {ci} rad");
    assert!(cm > 0.01, "the hand's middle target moved {cm} rad");
}

/// The same bundle with its `fseq` replaced.
fn with_fseq(datagram: &[u8], fseq: i32) -> Vec<u8> {
    let (_, packet) = rosc::decoder::decode_udp(datagram).expect("a built bundle");
    let OscPacket::Bundle(mut b) = packet else {
        panic!("the builder sends bundles");
    };
    for p in &mut b.content {
        if let OscPacket::Message(m) = p
            && m.args.first() == Some(&s("fseq"))
        {
            m.args[1] = OscType::Int(fseq);
        }
    }
    encode(&OscPacket::Bundle(b))
}
