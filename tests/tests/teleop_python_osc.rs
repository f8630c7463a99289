//! python-osc, an outside OSC implementation, sends TUIO 1.1 bundles (as a
//! TUIO tracker would: source, alive, set, fseq; one nested in a second
//! bundle) and a `/dexctl/accel` message over UDP to the teleop listener;
//! the decoder must see exactly the cursors and attitude sent. Without the
//! package (`pip install python-osc`) it prints `SKIPPED: …`; where `CI` or
//! `DEX_REQUIRE_PYTHON_OSC` is set (`.ci/run` sets it) a missing package is
//! a failure.

use std::net::SocketAddr;
use std::process::Command;
use std::time::{Duration, Instant};

use supervisor::teleop::listener::TuioListener;
use supervisor::teleop::tuio::{CursorEvent, TuioDecoder};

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
"#;

#[test]
fn python_osc_tuio_bundles_decode_into_the_cursors_sent() {
    if let Err(why) = dex_tests::python_modules("pythonosc", "python-osc") {
        dex_tests::skip_unless_required("DEX_REQUIRE_PYTHON_OSC", &why);
        return;
    }
    let mut listener = TuioListener::bind(SocketAddr::from(([127, 0, 0, 1], 0))).unwrap();
    let port = listener.local_addr().unwrap().port();
    let out = Command::new("python3")
        .args(["-c", SENDER_PY, &port.to_string()])
        .output()
        .expect("python3");
    assert!(
        out.status.success(),
        "sender failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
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
