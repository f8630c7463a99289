//! The board over a real PTY pair, driven as tactile_ctl drives it.

use super::*;
use tactile_ctl::protocol::RawPads;

/// A pad source with one pressed taxel on pad 1.
#[derive(Debug, Default, Clone, Copy)]
struct OneTaxel {
    depth_m: f32,
}

impl PadSource for OneTaxel {
    type Scene = OneTaxel;
    fn pad_scene(&self) -> Self::Scene {
        *self
    }
}

impl PadImages for OneTaxel {
    fn pad_depth(&self, finger: usize) -> [[f32; 16]; 16] {
        let mut img = [[0.0; 16]; 16];
        if finger == 1 {
            img[4][9] = self.depth_m;
        }
        img
    }
}

struct Host {
    port: TTYPort,
    dec: Decoder<BoardMsg>,
    enc: Encoder,
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<Result<(), BoardError>>>,
}

impl Host {
    fn new(world: Arc<Mutex<OneTaxel>>) -> Self {
        let (master, mut slave) = TTYPort::pair().expect("pty pair");
        slave
            .set_timeout(Duration::from_millis(50))
            .expect("timeout");
        let stop = Arc::new(AtomicBool::new(false));
        let s = stop.clone();
        let thread = std::thread::spawn(move || serve(master, world, &s, BoardConfig::default()));
        Self {
            port: slave,
            dec: Decoder::new(),
            enc: Encoder::new(),
            stop,
            thread: Some(thread),
        }
    }

    fn send(&mut self, msg: HostMsg) {
        let frame = self.enc.encode(&msg).expect("encode").to_vec();
        self.port.write_all(&frame).expect("write");
    }

    /// Messages received within `d`.
    fn collect(&mut self, d: Duration) -> Vec<BoardMsg> {
        let end = Instant::now() + d;
        let mut out = Vec::new();
        let mut buf = [0u8; 4096];
        while Instant::now() < end {
            if let Ok(n) = self.port.read(&mut buf) {
                let mut input = &buf[..n];
                while let Some(m) = self.dec.next(&mut input) {
                    out.push(m);
                }
            }
        }
        out
    }

    fn scans(&mut self, d: Duration) -> Vec<(u32, RawPads)> {
        self.collect(d)
            .into_iter()
            .filter_map(|m| match m {
                BoardMsg::Scan { seq, pads, .. } => Some((seq, pads)),
                BoardMsg::Status { .. } => None,
            })
            .collect()
    }
}

impl Drop for Host {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            assert!(t.join().expect("board thread").is_ok());
        }
    }
}

#[test]
fn scans_at_the_requested_rate_only_after_start() {
    let mut host = Host::new(Arc::new(Mutex::new(OneTaxel::default())));
    assert!(host.scans(Duration::from_millis(200)).is_empty());
    host.send(HostMsg::Start { rate_hz: 200 });
    let scans = host.scans(Duration::from_millis(1000));
    // 200 Hz for a second, less start-up; generous bounds, no timing claims.
    assert!(scans.len() > 100 && scans.len() < 260, "{}", scans.len());
    assert!(scans.windows(2).all(|w| w[1].0 == w[0].0 + 1));
    host.send(HostMsg::Stop);
    let _ = host.collect(Duration::from_millis(100));
    assert!(host.scans(Duration::from_millis(200)).is_empty());
    assert_eq!(host.dec.stats().dropped(), 0);
}

#[test]
fn tare_zeroes_the_offsets_and_pressure_shows() {
    let world = Arc::new(Mutex::new(OneTaxel::default()));
    let mut host = Host::new(world.clone());
    host.send(HostMsg::Start { rate_hz: 100 });
    let before = host.scans(Duration::from_millis(200));
    let mean = |p: &RawPads| p[0].iter().map(|&v| f64::from(v)).sum::<f64>() / 256.0;
    assert!(mean(&before.last().expect("a scan").1) > 150.0);
    host.send(HostMsg::Tare);
    let _ = host.collect(Duration::from_millis(100));
    let after = host.scans(Duration::from_millis(200));
    assert!(mean(&after.last().expect("a scan").1) < 5.0);
    world.lock().expect("world").depth_m = 0.001;
    let _ = host.collect(Duration::from_millis(100));
    let pressed = host.scans(Duration::from_millis(100));
    let pad = pressed.last().expect("a scan").1[1];
    assert!(pad[16 * 4 + 9] > 1000, "{}", pad[16 * 4 + 9]);
    assert!(pad[16 * 10 + 2] < 40, "{}", pad[16 * 10 + 2]);
}

#[test]
fn status_answers_commands_and_flags_a_clamped_rate() {
    let mut host = Host::new(Arc::new(Mutex::new(OneTaxel::default())));
    host.send(HostMsg::Start { rate_hz: 5000 });
    let msgs = host.collect(Duration::from_millis(100));
    assert!(msgs.iter().any(|m| matches!(
        m,
        BoardMsg::Status {
            rate_hz: 1000,
            fault: fault::RATE_CLAMPED,
            ..
        }
    )));
}

#[test]
fn an_overrun_is_reported_once_and_a_clamped_rate_until_the_next_start() {
    let mut board = Board::new(&BoardConfig::default());
    let depths = [[[0.0; 16]; 16]; PADS];
    board.command(HostMsg::Start { rate_hz: 0 }, &depths);
    assert_eq!(board.rate_hz(), 1);
    let fault_of = |m: BoardMsg| match m {
        BoardMsg::Status {
            fault, overruns, ..
        } => (fault, overruns),
        BoardMsg::Scan { .. } => panic!("not a status"),
    };
    assert_eq!(fault_of(board.take_status()), (fault::RATE_CLAMPED, 0));
    assert_eq!(fault_of(board.take_status()), (fault::RATE_CLAMPED, 0));
    board.command(HostMsg::Start { rate_hz: 500 }, &depths);
    board.overrun(3);
    assert_eq!(fault_of(board.take_status()), (fault::OVERRUN, 3));
    assert_eq!(fault_of(board.take_status()), (fault::NONE, 3));
}
