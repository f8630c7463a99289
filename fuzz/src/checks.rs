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
use tactile_ctl::protocol::{BoardMsg, Decoder, Encoder, HostMsg, PAD_TAXELS, PADS};

/// The DIAL loader (lexer, parser, checker, diagnostics): never panics,
/// every report renders, and the reports stay bounded (at most
/// `MAX_DIAGNOSTICS` diagnostics, output linear in the input).
pub fn dial(data: &[u8]) {
    fn library() -> &'static Library {
        static LIB: OnceLock<Library> = OnceLock::new();
        LIB.get_or_init(|| {
            let mut lib = Library::default();
            lib.poses.insert("open_hand".into());
            lib.add_val2(".PROGRAM relocate_object()\n.END\nretract 400 0 700 0 180 0\n")
                .expect("the fuzz library's VAL-II text is valid");
            lib
        })
    }
    let text = String::from_utf8_lossy(data);
    // A directory that does not exist: `@run` must fail cleanly, never read the disk.
    if let Err(d) = load_str(
        "fuzz.dial",
        &text,
        Path::new("/nonexistent/dial"),
        library(),
    ) {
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
}

fn tactile_stream<T>(data: &[u8], cuts: &[u8]) -> Vec<T>
where
    T: serde::de::DeserializeOwned + serde::Serialize + PartialEq + core::fmt::Debug,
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
pub fn cannelloni_udp(data: &[u8]) {
    let Ok(mut u) = udp().lock() else {
        return;
    };
    let data = &data[..data.len().min(65_000)];
    let before = u.bus.stats();
    if u.peer.send(data).is_err() {
        return;
    }
    let mut frames = 0u64;
    // Loopback delivery is immediate; allow a moment for a loaded machine.
    while let Ok(Some(_)) =
        u.bus
            .recv_timeout(Duration::from_micros(if frames == 0 { 2000 } else { 0 }))
    {
        frames += 1;
    }
    let after = u.bus.stats();
    assert!(frames <= (data.len() / 5) as u64 + 1);
    assert!(after.corrupt >= before.corrupt);
}

struct Tcp {
    bus: CannelloniTcp,
    addr: SocketAddr,
    client: Option<TcpStream>,
}

fn tcp() -> &'static std::sync::Mutex<Tcp> {
    static TCP: OnceLock<std::sync::Mutex<Tcp>> = OnceLock::new();
    TCP.get_or_init(|| {
        let probe = TcpListener::bind("127.0.0.1:0").expect("probe");
        let addr = probe.local_addr().expect("address");
        drop(probe);
        let uri = format!("cannelloni-tcp-listen:{addr}");
        let bus = CannelloniTcp::listen(&uri, &addr.to_string()).expect("cannelloni TCP server");
        std::sync::Mutex::new(Tcp {
            bus,
            addr,
            client: None,
        })
    })
}

/// The cannelloni TCP decoder of hand_ctl's bus (server side), fed each
/// input as stream bytes after the banner on one long-lived connection
/// (reconnected when the server drops it for corruption): never panics,
/// never yields more frames than the bytes can hold.
pub fn cannelloni_tcp(data: &[u8]) {
    use std::io::{Read, Write};
    let Ok(mut t) = tcp().lock() else {
        return;
    };
    if t.client.is_none() || !t.bus.connected() {
        let Ok(mut c) = TcpStream::connect(t.addr) else {
            return;
        };
        let _ = c.set_nodelay(true);
        let _ = c.set_nonblocking(true);
        if c.write_all(BANNER).is_err() {
            return;
        }
        t.client = Some(c);
        // Let the server accept and read the banner.
        let _ = t.bus.recv_timeout(Duration::from_millis(5));
    }
    let Some(c) = t.client.as_mut() else {
        return;
    };
    // Drain what the server sent us (its banner), so our buffers never fill.
    let mut sink = [0u8; 4096];
    while let Ok(n) = c.read(&mut sink) {
        if n == 0 {
            break;
        }
    }
    if c.write_all(data).is_err() {
        t.client = None;
        return;
    }
    let mut frames = 0u64;
    while let Ok(Some(_)) =
        t.bus
            .recv_timeout(Duration::from_micros(if frames == 0 { 500 } else { 0 }))
    {
        frames += 1;
        // A record left incomplete by the previous input may end in this one.
        assert!(frames <= (data.len() / 5) as u64 + 3);
    }
}
