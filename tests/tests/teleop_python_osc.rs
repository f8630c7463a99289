//! python-osc, an outside OSC implementation, sends TUIO 1.1 bundles (as a
//! TUIO tracker would: source, alive, set, fseq; one nested in a second
//! bundle) and a `/dexctl/accel` message over UDP to the teleop listener;
//! the decoder must see exactly the cursors and attitude sent. And as a
//! tracker driving the `dexctl teleop` binary on the emulated set: a
//! stream at 100 Hz that registers thumb and index and slides the index
//! moves the hand (`hand/state`), and the mapper's JSON shows the two
//! fingers registered from python-osc's source. Without the
//! package (`pip install python-osc`) it prints `SKIPPED: …`; where `CI` or
//! `DEX_REQUIRE_PYTHON_OSC` is set (`.ci/run` sets it) a missing package is
//! a failure.

use std::net::SocketAddr;
use std::process::Command;
use std::time::{Duration, Instant};

mod teleop_support;

use dex_tests::EmulatedSet;
use supervisor::teleop::listener::TuioListener;
use supervisor::teleop::tuio::{CursorEvent, TuioDecoder};
use teleop_support::{HandWatch, Teleop, change, fingers};

const SENDER_PY: &str = r#"
import sys
from pythonosc import udp_client, osc_bundle_builder, osc_message_builder

client = udp_client.SimpleUDPClient("127.0.0.1", int(sys.argv[1]))

def msg(addr, *args):
    m = osc_message_builder.OscMessageBuilder(address=addr)
    for a in args:
        m.add_arg(a)
    return m.build()

def frame(alive, sets, fseq):
    b = osc_bundle_builder.OscBundleBuilder(osc_bundle_builder.IMMEDIATELY)
    b.add_content(msg("/tuio/2Dcur", "source", "python-osc@127.0.0.1"))
    b.add_content(msg("/tuio/2Dcur", "alive", *alive))
    for s in sets:
        b.add_content(msg("/tuio/2Dcur", "set", *s))
    b.add_content(msg("/tuio/2Dcur", "fseq", fseq))
    return b.build()

client.send(frame([5, 6], [(5, 0.25, 0.5, 0.1, 0.0, 0.0), (6, 0.75, 0.5, 0.0, 0.0, 0.0)], 1))
outer = osc_bundle_builder.OscBundleBuilder(osc_bundle_builder.IMMEDIATELY)
outer.add_content(frame([6], [(6, 0.8, 0.4, 0.5, -1.0, 2.0)], 2))
client.send(outer.build())
client.send(frame([6], [(6, 0.1, 0.1, 0.0, 0.0, 0.0)], 1))  # late: must be dropped
client.send_message("/dexctl/accel", [0.0, -0.5, -0.866])
# A tracker keeps its socket while the listener reads (a datagram whose
# sending socket has closed is dropped: its owner cannot be told).
sys.stdin.read()
"#;

#[test]
fn python_osc_tuio_bundles_decode_into_the_cursors_sent() {
    if let Err(why) = dex_tests::python_modules("pythonosc", "python-osc") {
        dex_tests::skip_unless_required("DEX_REQUIRE_PYTHON_OSC", &why);
        return;
    }
    let mut listener = TuioListener::bind(SocketAddr::from(([127, 0, 0, 1], 0)), &[]).unwrap();
    let port = listener.local_addr().unwrap().port();
    let mut sender = Command::new("python3")
        .args(["-c", SENDER_PY, &port.to_string()])
        .stdin(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("python3");
    let mut dec = TuioDecoder::new();
    let mut frames = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(10);
    let mut datagrams = 0;
    while datagrams < 4 {
        let d = listener
            .recv_until(deadline)
            .unwrap()
            .expect("4 datagrams within 10 s");
        dec.feed(d.bytes, 0, &mut frames);
        datagrams += 1;
    }
    drop(sender.stdin.take());
    let out = sender.wait_with_output().expect("python3");
    assert!(
        out.status.success(),
        "sender failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(dec.counters().dropped(), 1, "{:?}", dec.counters());
    assert_eq!(dec.counters().late_frames, 1);
    assert_eq!(frames.len(), 2);
    assert_eq!(frames[0].events.len(), 2);
    assert!(
        matches!(frames[0].events[0], CursorEvent::Added(c) if c.key.session == 5 && c.x == 0.25 && c.vx == 0.1)
    );
    assert!(matches!(frames[1].events[0], CursorEvent::Removed(c) if c.key.session == 5));
    let live: Vec<_> = dec.cursors().collect();
    assert_eq!(live.len(), 1);
    let c = live[0];
    assert_eq!(
        (c.key.session, c.x, c.y, c.vx, c.vy, c.accel),
        (6, 0.8, 0.4, 0.5, -1.0, 2.0)
    );
    assert_eq!(dec.source_name(c.key.source), Some("python-osc@127.0.0.1"));
    assert_eq!(dec.attitude().unwrap().g, [0.0, -0.5, -0.866]);
}

/// A tracker's stream: thumb (session 5) alone for 5 frames, then with the
/// index (session 6) still for 40, then the index sliding right by a tenth
/// of the surface over 100 frames, then both still for 30; one bundle per
/// 10 ms, fseq from 1, nothing lifted at the end.
const TRACKER_PY: &str = r#"
import sys, time
from pythonosc import udp_client, osc_bundle_builder, osc_message_builder

client = udp_client.SimpleUDPClient("127.0.0.1", int(sys.argv[1]))
thumb = (float(sys.argv[2]), float(sys.argv[3]))
index = (float(sys.argv[4]), float(sys.argv[5]))

def msg(addr, *args):
    m = osc_message_builder.OscMessageBuilder(address=addr)
    for a in args:
        m.add_arg(a)
    return m.build()

def frame(sets, fseq):
    b = osc_bundle_builder.OscBundleBuilder(osc_bundle_builder.IMMEDIATELY)
    b.add_content(msg("/tuio/2Dcur", "source", "python-osc@127.0.0.1"))
    b.add_content(msg("/tuio/2Dcur", "alive", *[s[0] for s in sets]))
    for s in sets:
        b.add_content(msg("/tuio/2Dcur", "set", *s))
    b.add_content(msg("/tuio/2Dcur", "fseq", fseq))
    return b.build()

start = time.monotonic()
fseq = 0
def send(sets):
    global fseq
    fseq += 1
    time.sleep(max(0.0, start + 0.01 * fseq - time.monotonic()))
    client.send(frame(sets, fseq))

t = (5, thumb[0], thumb[1], 0.0, 0.0, 0.0)
for _ in range(5):
    send([t])
for _ in range(40):
    send([t, (6, index[0], index[1], 0.0, 0.0, 0.0)])
for k in range(100):
    send([t, (6, index[0] + 0.1 * (k + 1) / 100, index[1], 0.1, 0.0, 0.0)])
for _ in range(30):
    send([t, (6, index[0] + 0.1, index[1], 0.0, 0.0, 0.0)])
print(fseq)
"#;

#[test]
fn python_osc_as_a_tracker_drives_the_mapper_and_the_emulated_hand() {
    if let Err(why) = dex_tests::python_modules("pythonosc", "python-osc") {
        dex_tests::skip_unless_required("DEX_REQUIRE_PYTHON_OSC", &why);
        return;
    }
    let set = EmulatedSet::up("tposc", "models/worlds/default.toml");
    let dir = tempfile::tempdir().expect("tmp");
    let teleop = Teleop::start(&set, dir.path());
    let mut hand = HandWatch::open(&set.prefix);
    let before = hand.joints(1);
    // Where the default region maps the hand's own thumb and index tips.
    let out = Command::new("python3")
        .args([
            "-c",
            TRACKER_PY,
            &teleop.addr.port().to_string(),
            "0.61",
            "0.55",
            "0.46",
            "0.61",
        ])
        .output()
        .expect("python3");
    assert!(
        out.status.success(),
        "tracker failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let sent: u64 = String::from_utf8_lossy(&out.stdout)
        .trim()
        .parse()
        .expect("the tracker prints its frame count");
    if let Err(tuio) = teleop.wait_frames(sent) {
        panic!("the mapper applied {tuio} of {sent} frames");
    }
    std::thread::sleep(Duration::from_millis(300));
    let after = hand.joints(1);
    let last = teleop.last().expect("a line");
    let (lines, _) = teleop.stop();
    assert_eq!(
        last["tuio"]["dropped"].as_u64(),
        Some(0),
        "{}",
        last["tuio"]
    );
    let mut got = fingers(&last);
    got.sort();
    let src = "python-osc@127.0.0.1".to_string();
    assert_eq!(
        got,
        vec![
            ("index".to_string(), src.clone(), 6),
            ("thumb".to_string(), src, 5)
        ]
    );
    let moved = lines.iter().filter(|l| l["moved"] == true).count();
    assert!(moved > 50, "{moved} cycles moved of {}", lines.len());
    let c = change(before, after);
    assert!(
        c > 0.02,
        "index joints moved {c} rad: {before:?} -> {after:?}"
    );
}
