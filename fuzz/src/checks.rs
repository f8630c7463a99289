//! The bodies of the fuzz targets: one function per parser of outside
//! input, taking arbitrary bytes. libFuzzer calls them from
//! `fuzz_targets/*.rs` (nightly, `cargo fuzz run`); on stable the same
//! functions run as bounded proptests and over the committed corpus in
//! `tests/tests/fuzz_inputs.rs` (which includes this file by path). Each
//! panics (an assertion) when the parser misbehaves: a crash, an
//! inconsistent count, a message that does not round-trip, output without
//! bound.

use std::net::{SocketAddr, TcpListener, TcpStream, UdpSocket};
use std::path::Path;
use std::sync::OnceLock;
use std::time::Duration;

use hand_ctl::bus::CanBus;
use hand_ctl::bus::codec::{self, Record};
use hand_ctl::bus::tcp::{BANNER, CannelloniTcp};
use hand_ctl::bus::udp::CannelloniUdp;
use supervisor::dial::{Library, load_str};
use supervisor::teleop::builder::{SetArgs, cursor_bundle};
use supervisor::teleop::tuio::{MAX_CURSORS_PER_SOURCE, MAX_SOURCES, TuioDecoder};
use tactile_ctl::protocol::{BoardMsg, Decoder, Encoder, HostMsg, PAD_TAXELS, PADS};

fn dial_library() -> &'static Library {
    static LIB: OnceLock<Library> = OnceLock::new();
    LIB.get_or_init(|| {
        let mut lib = Library::default();
        lib.poses.insert("open_hand".into());
        lib.add_val2(".PROGRAM relocate_object()\n.END\nretract 400 0 700 0 180 0\n")
            .expect("the fuzz library's VAL-II text is valid");
        lib
    })
}

/// Loads `data` as a DIAL script from a directory that does not exist
/// (`@run` must fail cleanly, never read the disk).
fn dial_load(data: &[u8]) -> (String, Option<supervisor::dial::diag::Diagnostics>) {
    let text = String::from_utf8_lossy(data).into_owned();
    let r = load_str(
        "fuzz.dial",
        &text,
        Path::new("/nonexistent/dial"),
        dial_library(),
    );
    (text, r.err())
}

/// The DIAL loader (lexer, parser, checker): never panics, reports at most
/// `MAX_DIAGNOSTICS` diagnostics, and every place a diagnostic points at
/// lies inside the script (so it can be shown).
pub fn dial(data: &[u8]) {
    let (text, diags) = dial_load(data);
    let Some(d) = diags else {
        return;
    };
    assert!(d.0.len() <= supervisor::dial::diag::MAX_DIAGNOSTICS);
    for g in &d.0 {
        let len = g.source.text.len();
        for span in std::iter::once(&g.span).chain(g.others.iter().map(|(s, _)| s)) {
            assert!(
                span.start <= span.end && span.end <= len,
                "{span:?} outside {} bytes of {} ({} bytes of input)",
                len,
                g.source.name,
                text.len()
            );
        }
    }
}

/// The DIAL loader and its diagnostics' rendering: every report renders,
/// and the output stays linear in the input.
pub fn dial_render(data: &[u8]) {
    let (text, diags) = dial_load(data);
    let Some(d) = diags else {
        return;
    };
    assert!(d.0.len() <= supervisor::dial::diag::MAX_DIAGNOSTICS);
    let out = d.render();
    // Each diagnostic shows at most a few source lines and labels.
    assert!(
        out.len() <= 4096 + d.0.len() * (2048 + 8 * text.len().min(4096)),
        "{} bytes of diagnostics for {} bytes of script",
        out.len(),
        text.len()
    );
}

fn tactile_stream<T>(data: &[u8], cuts: &[u8]) -> Vec<T>
where
    T: tactile_ctl::protocol::LinkMessage + serde::Serialize + PartialEq + core::fmt::Debug,
{
    let mut dec = Decoder::<T>::new();
    let mut out = Vec::new();
    let mut rest = data;
    let mut i = 0;
    while !rest.is_empty() {
        let n = (usize::from(cuts.get(i % cuts.len().max(1)).copied().unwrap_or(255)) + 1)
            .min(rest.len());
        i += 1;
        let (mut now, later) = rest.split_at(n);
        while let Some(m) = dec.next(&mut now) {
            out.push(m);
        }
        assert!(now.is_empty());
        rest = later;
    }
    let stats = *dec.stats();
    assert_eq!(stats.bytes, data.len() as u64);
    assert_eq!(stats.frames_ok, out.len() as u64);
    assert!(stats.resynced <= stats.frames_ok);
    // Accepted messages round-trip through a fresh encoder and decoder.
    let mut enc = Encoder::new();
    let mut again = Decoder::<T>::new();
    for m in &out {
        let mut frame = enc.encode(m).expect("an accepted message encodes");
        assert_eq!(again.next(&mut frame).as_ref(), Some(m));
    }
    out
}

/// The tactile link decoder, on arbitrary streams cut into reads of
/// arbitrary sizes: counters add up, accepted messages round-trip, no
/// taxel over 4095 is accepted, and garbage before a 0x00 never keeps the
/// good frame after it from decoding.
pub fn tactile(input: &[u8]) {
    // The first 8 bytes choose the read sizes; the rest is the stream.
    let (cuts, data) = input.split_at(input.len().min(8));
    for m in tactile_stream::<BoardMsg>(data, cuts) {
        if let BoardMsg::Scan { pads, .. } = m {
            assert!(
                pads.iter()
                    .flatten()
                    .all(|&v| v <= tactile_ctl::protocol::MAX_COUNT)
            );
        }
    }
    tactile_stream::<HostMsg>(data, cuts);
    let mut pads = [[0u16; PAD_TAXELS]; PADS];
    for (i, v) in pads.iter_mut().flatten().enumerate() {
        *v = data.get(i).map_or(i as u16 % 4096, |&b| u16::from(b) * 16);
    }
    let scan = BoardMsg::Scan {
        seq: data.len() as u32,
        board_time_us: 7,
        pads,
    };
    let mut enc = Encoder::new();
    let mut stream = data.to_vec();
    stream.push(0);
    stream.extend_from_slice(enc.encode(&scan).expect("encode"));
    let got = tactile_stream::<BoardMsg>(&stream, cuts);
    assert_eq!(got.last(), Some(&scan));
}

/// The TUIO decoder (`supervisor::teleop::tuio`) on an arbitrary datagram,
/// twice, then a good frame: no panic; live cursors on the surface with
/// finite numbers, within the limits; a finite attitude; the good frame that
/// follows garbage is applied.
pub fn tuio(data: &[u8]) {
    let mut dec = TuioDecoder::new();
    let mut frames = Vec::new();
    dec.feed(data, 1, &mut frames);
    dec.feed(data, 2, &mut frames);
    assert!(dec.cursors().count() <= MAX_SOURCES * MAX_CURSORS_PER_SOURCE);
    for c in dec.cursors() {
        assert!(
            (0.0..=1.0).contains(&c.x) && (0.0..=1.0).contains(&c.y),
            "{c:?}"
        );
        assert!(
            c.vx.is_finite() && c.vy.is_finite() && c.accel.is_finite(),
            "{c:?}"
        );
    }
    if let Some(a) = dec.attitude() {
        assert!(a.g.iter().all(|v| v.is_finite()), "{a:?}");
    }
    let before = dec.frames_applied();
    let good = cursor_bundle(Some("fuzz-check@0"), &[7], &[SetArgs::at(7, 0.5, 0.5)], -1);
    dec.feed(&good, 3, &mut frames);
    if dec.frames_applied() == before {
        assert!(
            dec.counters().too_many_sources > 0,
            "a good frame after garbage was dropped"
        );
    } else {
        assert!(dec.cursors().any(|c| c.key.session == 7 && c.x == 0.5));
    }
}

/// The manifest parser and checker: never panics; an error names the file
/// and, when it has a place, a line and column inside the text.
pub fn manifest(data: &[u8]) {
    let text = String::from_utf8_lossy(data);
    match supervisor::launch::manifest::parse(&text, "fuzz.toml", Path::new("/nonexistent")) {
        Ok(l) => {
            // Accepted values are in range (checked again here).
            let m = &l.manifest;
            assert!((1..=1000).contains(m.hand_ctl.rate_hz.get_ref()));
            assert!((1..=1000).contains(m.tactile_ctl.rate_hz.get_ref()));
            let st = *m.supervisor.startup_timeout_s.get_ref();
            assert!(st.is_finite() && st > 0.0 && st <= 3600.0);
        }
        Err(e) => {
            assert_eq!(e.file, "fuzz.toml");
            if let Some((line, col)) = e.line_col {
                assert!(line >= 1 && col >= 1);
                assert!(line <= text.lines().count().max(1) + 1, "{e}");
            }
        }
    }
}

/// The bridge's parsers of VAL-II monitor output (`WHERE`, `STATUS`,
/// error lines) on arbitrary lines: never panic; what parses is finite.
pub fn val2_lines(data: &[u8]) {
    let text = String::from_utf8_lossy(data);
    let lines: Vec<String> = text.split(['\n', '\r']).map(str::to_string).collect();
    if let Ok(w) = arm_bridge::protocol::parse_where(&lines) {
        assert!(w.joints_deg.iter().all(|v| v.is_finite()));
        assert!(w.location.values().iter().all(|v| v.is_finite()));
    }
    let _ = arm_bridge::protocol::parse_status(&lines);
    for l in &lines {
        let _ = arm_bridge::protocol::ControllerError::from_line(l);
    }
}

/// ALTER path-mode packets on both sides (status packets read by the
/// bridge, corrections read by the controller): never panic, and a packet
/// that decodes encodes back to the same bytes.
pub fn alter_packets(data: &[u8]) {
    use arm_bridge::protocol::{Correction, PACKET_LEN, StatusPacket};
    for chunk in data.chunks(PACKET_LEN) {
        let mut p = [0u8; PACKET_LEN];
        p[..chunk.len()].copy_from_slice(chunk);
        if let Ok(s) = StatusPacket::decode(&p) {
            assert_eq!(s.encode(), p);
            assert!(s.location().values().iter().all(|v| v.is_finite()));
        }
        if let Ok(c) = Correction::decode(&p) {
            assert_eq!(c.encode(), p);
            assert!(c.mm_deg().iter().all(|v| v.is_finite()));
        }
    }
}

/// The emulated PUMA controller fed arbitrary bytes from the host (monitor
/// lines, path-mode packets, control bytes), 1 ms per byte: never panics,
/// and its output stays bounded.
pub fn puma_controller(data: &[u8]) {
    let mut lib = hw_emu::puma::files::Library::default();
    let _ = lib.load_str(".PROGRAM relocate_object()\n.END\n", "fuzz.pg");
    let mut c =
        hw_emu::puma::controller::Controller::new(lib, [0.0, -1.0, 1.0, 0.0, 0.5, 0.0], 50.0);
    let mut out = 0usize;
    let mut now = 0.0;
    for &b in data {
        now += 0.001;
        c.input(b, now);
        c.tick(now);
        while let Some(chunk) = c.take_output() {
            out += chunk.len();
        }
    }
    // Let what was started run for a while (bounded: 5 s of controller time).
    for _ in 0..500 {
        now += 0.01;
        c.tick(now);
        while let Some(chunk) = c.take_output() {
            out += chunk.len();
        }
    }
    assert!(c.joints().iter().all(|q| q.is_finite()));
    assert!(
        out <= 64 * 1024 + 256 * data.len(),
        "{out} bytes of output for {} bytes of input",
        data.len()
    );
}

/// The cannelloni record codec walked over an arbitrary stream, as the TCP
/// reader does: never panics, always progresses.
pub fn cannelloni_records(data: &[u8]) {
    let mut pos = 0;
    while pos < data.len() {
        match codec::take(&data[pos..]) {
            Record::Frame { frame, used } => {
                assert!((5..=13).contains(&used) && usize::from(frame.len) + 5 == used);
                pos += used;
            }
            Record::Fd { used } => {
                assert!((6..=70).contains(&used));
                pos += used;
            }
            Record::Incomplete | Record::Corrupt => break,
        }
    }
}

struct Udp {
    bus: CannelloniUdp,
    peer: UdpSocket,
}

fn udp() -> &'static std::sync::Mutex<Udp> {
    static UDP: OnceLock<std::sync::Mutex<Udp>> = OnceLock::new();
    UDP.get_or_init(|| {
        let peer = UdpSocket::bind("127.0.0.1:0").expect("peer socket");
        let remote = peer.local_addr().expect("peer address");
        let probe = UdpSocket::bind("127.0.0.1:0").expect("probe");
        let local: SocketAddr = probe.local_addr().expect("local address");
        drop(probe);
        let uri = format!("cannelloni:{local}@{remote}");
        let bus = CannelloniUdp::open(&uri, local, remote).expect("cannelloni UDP bus");
        peer.connect(local).expect("connect the peer");
        std::sync::Mutex::new(Udp { bus, peer })
    })
}

/// The cannelloni UDP decoder of hand_ctl's bus, fed each input as one
/// datagram from its configured peer over loopback: never panics, counts a
/// datagram it refuses, and yields at most as many frames as fit in it.
///
/// Each input is followed by a marker datagram (one frame whose data are
/// this execution's number), and the check reads until the marker: the
/// loopback socket keeps the peer's order, so every frame of the input
/// has been read by then, and no execution waits on a timeout.
pub fn cannelloni_udp(data: &[u8]) {
    static RUN: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let Ok(mut u) = udp().lock() else {
        return;
    };
    let data = &data[..data.len().min(65_000)];
    let run = RUN.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let marker = hand_ctl::bus::CanFrame::new(MARKER_ID, &run.to_le_bytes());
    // cannelloni v2 header (version 2, data, sequence, one frame), one record.
    let mut datagram = [0u8; 5 + codec::MAX_RECORD];
    datagram[..5].copy_from_slice(&[2, 0, 0, 0, 1]);
    let len = 5 + codec::put(&marker, &mut datagram[5..]);
    let before = u.bus.stats();
    if u.peer.send(data).is_err() || u.peer.send(&datagram[..len]).is_err() {
        return;
    }
    let mut frames = 0u64;
    loop {
        match u.bus.recv_timeout(Duration::from_secs(2)) {
            Ok(Some(f)) if f.id == MARKER_ID && f.data() == run.to_le_bytes() => break,
            Ok(Some(f)) if f.id == MARKER_ID => {} // an earlier execution's marker
            Ok(Some(_)) => frames += 1,
            Ok(None) => panic!("the marker datagram of execution {run} never came"),
            Err(_) => return,
        }
    }
    let after = u.bus.stats();
    assert!(frames <= (data.len() / 5) as u64 + 1);
    assert!(after.corrupt >= before.corrupt);
}

/// CAN id of the marker frame that ends each UDP execution.
const MARKER_ID: u32 = 0x7FF;

struct Tcp {
    bus: CannelloniTcp,
    addr: SocketAddr,
}

fn tcp() -> &'static std::sync::Mutex<Tcp> {
    static TCP: OnceLock<std::sync::Mutex<Tcp>> = OnceLock::new();
    TCP.get_or_init(|| {
        // libFuzzer's own main does not ignore SIGPIPE as Rust's does: a
        // write to a connection the server has dropped must be an error,
        // not the end of the process.
        // SAFETY: setting a signal's disposition to SIG_IGN has no preconditions.
        unsafe { libc::signal(libc::SIGPIPE, libc::SIG_IGN) };
        let probe = TcpListener::bind("127.0.0.1:0").expect("probe");
        let addr = probe.local_addr().expect("address");
        drop(probe);
        let uri = format!("cannelloni-tcp-listen:{addr}");
        let bus = CannelloniTcp::listen(&uri, &addr.to_string()).expect("cannelloni TCP server");
        std::sync::Mutex::new(Tcp { bus, addr })
    })
}

/// The cannelloni TCP decoder of hand_ctl's bus (server side), fed each
/// input as the stream of one connection after its banner: never panics,
/// never yields more frames than the bytes can hold. The client shuts its
/// side after the input, so the server has read everything once it has
/// dropped the connection (end of stream, or corruption) and no execution
/// waits on a timeout.
pub fn cannelloni_tcp(data: &[u8]) {
    use std::io::Write;
    let Ok(mut t) = tcp().lock() else {
        return;
    };
    let Ok(mut c) = TcpStream::connect(t.addr) else {
        return;
    };
    let _ = c.set_nodelay(true);
    if c.write_all(BANNER).is_err() || c.write_all(data).is_err() {
        return;
    }
    let _ = c.shutdown(std::net::Shutdown::Write);
    let accepted = t.bus.connects() + 1;
    let mut frames = 0u64;
    let deadline = std::time::Instant::now() + Duration::from_secs(2);
    // Polls without waiting: the handshake is done when `connect` returns,
    // so the server accepts, reads and drops the connection within a few
    // calls.
    while t.bus.connects() < accepted || t.bus.connected() {
        match t.bus.recv_timeout(Duration::ZERO) {
            Ok(Some(_)) => frames += 1,
            Ok(None) => assert!(
                std::time::Instant::now() < deadline,
                "the server never finished a {}-byte connection",
                data.len()
            ),
            Err(_) => return,
        }
    }
    assert!(frames <= (data.len() / 5) as u64);
    // The server's banner to us is left unread: closing after the server
    // did cannot reset its side.
    drop(c);
}
