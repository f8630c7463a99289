//! Who may drive through the mapper's TUIO port, judged by `dexctl teleop
//! --json` on the emulated set and by `hand/state`:
//!
//! - another local user's TUIO (a thumb stroke sent to the loopback port
//!   as uid nobody) moves nothing, none of it is decoded, and every
//!   datagram is counted as `stranger`; the same datagrams from this user
//!   then drive the thumb (so the test can see motion);
//! - a non-loopback TUIO address without `teleop.tuio_allow` is refused,
//!   saying how to allow a tablet;
//! - 64 sources each sending one datagram do not lock a tracker out: one
//!   starting right after them drives the hand within 2 s.

mod teleop_support;

use std::net::UdpSocket;
use std::time::Duration;

use dex_tests::{EmulatedSet, hex, wait_until};
use shm_layout::monotonic_ns;
use supervisor::teleop::builder::{SetArgs, cursor_bundle};
use supervisor::teleop::trace::{TraceRecord, replay};
use teleop_support::{HandWatch, Teleop, change, fingers};

/// The thumb where the default region maps the hand's own thumb tip.
const THUMB_AT: [f32; 2] = [0.61, 0.55];
const THUMB: usize = 0;
const MS: u64 = 1_000_000;

/// Frame `i` of a thumb stroke from `source`: 10 % of the surface over 100 frames.
fn stroke(source: &str, i: i32) -> Vec<u8> {
    let x = THUMB_AT[0] + 0.1 * i as f32 / 100.0;
    cursor_bundle(Some(source), &[1], &[SetArgs::at(1, x, THUMB_AT[1])], i)
}

fn records(source: &str) -> Vec<TraceRecord> {
    (1..=100)
        .map(|i| TraceRecord {
            t_ns: u64::from(i as u32) * 10 * MS,
            datagram: stroke(source, i),
        })
        .collect()
}

#[test]
fn another_users_tuio_moves_nothing_and_is_counted_as_stranger() {
    const SRC: &str = "stranger@127.0.0.1";
    let set = EmulatedSet::up("tstranger", "models/worlds/default.toml");
    let dir = tempfile::tempdir().expect("tmp");
    let teleop = Teleop::start(&set, dir.path());
    let mut hand = HandWatch::open(&set.prefix);
    let before = hand.desired(THUMB);
    let mut args = vec![
        "0".to_string(),
        teleop.addr.port().to_string(),
        "10".into(),
        "1".into(),
    ];
    args.extend((1..=100).map(|i| hex(&stroke(SRC, i))));
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let Some(mut cmd) = dex_tests::as_stranger(dex_tests::STRANGER_UDP_SENDER, &args) else {
        return;
    };
    let out = cmd.output().expect("run the stranger");
    let said = String::from_utf8_lossy(&out.stdout);
    assert!(
        said.contains("sent 100"),
        "the stranger: {said}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let counted = wait_until(Duration::from_secs(5), || {
        teleop
            .last()
            .is_some_and(|l| l["tuio"]["stranger"].as_u64() == Some(100))
    });
    let last = teleop.last().expect("a line");
    assert!(
        counted,
        "the mapper counted {} of 100 strangers' datagrams",
        last["tuio"]
    );
    assert_eq!(
        last["tuio"]["frames"], 0,
        "a stranger's frame was applied: {}",
        last["tuio"]
    );
    assert!(
        fingers(&last).is_empty(),
        "a stranger's touch registered: {}",
        last["tuio"]
    );
    let c = change(before, hand.desired(THUMB));
    assert!(
        c < 1e-6,
        "the thumb's target moved {c} rad on a stranger's TUIO"
    );

    // The same stroke from this user drives the thumb.
    replay(&records("ours@127.0.0.1"), teleop.addr).expect("replay");
    teleop.wait_frames(100).expect("our frames applied");
    std::thread::sleep(Duration::from_millis(300));
    let c = change(before, hand.desired(THUMB));
    assert!(c > 0.005, "our own stroke moved the thumb's target {c} rad");
    let (lines, stderr) = teleop.stop();
    let last = lines.last().expect("lines");
    assert_eq!(last["tuio"]["stranger"], 100, "{}", last["tuio"]);
    assert!(
        stderr.contains("100 datagrams of strangers dropped"),
        "the summary does not count the strangers: {stderr}"
    );
}

#[test]
fn a_lan_tuio_address_without_an_allow_list_is_refused_saying_how_to_allow_a_tablet() {
    let prefix = dex_tests::unique_prefix("tlan");
    let _guard = dex_tests::PrefixGuard(prefix.clone());
    let (st, out, err) = dex_tests::run("dexctl", &["teleop", "--tuio", "0.0.0.0:0"], &prefix);
    assert!(
        !st.success(),
        "a LAN listener without an allow-list started: {out}{err}"
    );
    assert!(
        err.contains("tuio_allow = [\"192.0.2.7\"") && err.contains("0.0.0.0:0"),
        "the refusal does not say how to allow a tablet: {err}"
    );
}

#[test]
fn sixty_four_sources_do_not_lock_out_a_tracker_that_drives_within_2_s() {
    const TRACKER: &str = "tablet@127.0.0.1";
    let set = EmulatedSet::up("tsources", "models/worlds/default.toml");
    let dir = tempfile::tempdir().expect("tmp");
    let teleop = Teleop::start(&set, dir.path());
    let mut hand = HandWatch::open(&set.prefix);
    let before = hand.desired(THUMB);
    // 64 sources, each from a port of its own, each one datagram: a
    // source, an empty alive, an fseq.
    let spoofers: Vec<UdpSocket> = (0..64)
        .map(|_| UdpSocket::bind("127.0.0.1:0").expect("spoofer"))
        .collect();
    for (i, s) in spoofers.iter().enumerate() {
        let name = format!("spoof{i}@127.0.0.1");
        s.send_to(&cursor_bundle(Some(&name), &[], &[], 1), teleop.addr)
            .expect("spoof");
    }
    let t0 = monotonic_ns();
    replay(&records(TRACKER), teleop.addr).expect("replay");
    std::thread::sleep(Duration::from_millis(300));
    let after = hand.desired(THUMB);
    let (lines, _) = teleop.stop();
    let drove = lines
        .iter()
        .find(|l| l["moved"] == true && fingers(l).iter().any(|(_, source, _)| source == TRACKER));
    let last = lines.last().expect("lines");
    let Some(drove) = drove else {
        panic!("the tracker never drove: {}", last["tuio"]);
    };
    let after_s = (drove["t_ns"].as_u64().expect("t_ns") - t0) as f64 * 1e-9;
    assert!(
        after_s < 2.0,
        "the tracker drove {after_s:.2} s after it started"
    );
    let c = change(before, after);
    assert!(
        c > 0.005,
        "the tracker's stroke moved the thumb's target {c} rad"
    );
    assert_eq!(
        last["tuio"]["counters"]["too_many_sources"], 0,
        "{}",
        last["tuio"]
    );
}
