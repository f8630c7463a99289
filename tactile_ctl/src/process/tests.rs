//! The controller against a scripted board: bring-up order, tare, contact
//! events, and a stream with garbage injected into it.

use super::*;
use crate::protocol::{PAD_TAXELS, RawPads};

#[derive(Debug, Default)]
struct FakeLink {
    sent: Vec<HostMsg>,
    decoder: Decoder<HostMsg>,
}

impl Link for FakeLink {
    fn read(&mut self, _buf: &mut [u8], _timeout: Duration) -> std::io::Result<usize> {
        Ok(0)
    }
    fn write_all(&mut self, mut bytes: &[u8]) -> std::io::Result<()> {
        while let Some(m) = self.decoder.next(&mut bytes) {
            self.sent.push(m);
        }
        Ok(())
    }
}

#[derive(Debug, Default)]
struct Recorder {
    seqs: Vec<u32>,
    contacts: Vec<(usize, bool)>,
    last: Option<Box<TactileScan>>,
}

impl Sink for Recorder {
    fn publish(&mut self, scan: &mut TactileScan) {
        self.seqs.push(scan.seq);
        self.last = Some(Box::new(*scan));
    }
    fn contact(&mut self, finger: usize, onset: bool) {
        self.contacts.push((finger, onset));
    }
}

/// Untared board output: offsets, plus a pressed 3×3 patch on pad 2 if `press`.
fn pads(press: bool) -> RawPads {
    let mut p = [[0u16; PAD_TAXELS]; PADS];
    for (f, pad) in p.iter_mut().enumerate() {
        for (i, v) in pad.iter_mut().enumerate() {
            *v = 50 + ((i * 13 + f) % 40) as u16;
            let (r, c) = (i / 16, i % 16);
            if press && f == 2 && (6..9).contains(&r) && (6..9).contains(&c) {
                *v += 900;
            }
        }
    }
    p
}

struct Board {
    enc: Encoder,
    seq: u32,
}

impl Board {
    fn scan(&mut self, press: bool) -> Vec<u8> {
        self.seq += 1;
        let msg = BoardMsg::Scan {
            seq: self.seq,
            board_time_us: u64::from(self.seq) * 10_000,
            pads: pads(press),
        };
        self.enc.encode(&msg).expect("encode").to_vec()
    }
    fn status(&mut self) -> Vec<u8> {
        let msg = BoardMsg::Status {
            seq: self.seq,
            rate_hz: 100,
            overruns: 0,
            fault: fault::NONE,
        };
        self.enc.encode(&msg).expect("encode").to_vec()
    }
}

/// A controller brought up: opened, acknowledged, tared.
fn running() -> (Controller, FakeLink, Recorder, Board) {
    let mut ctl = Controller::new(100, ChainConfig::default(), Calibration::unity());
    let mut link = FakeLink::default();
    let mut rec = Recorder::default();
    let mut board = Board {
        enc: Encoder::new(),
        seq: 0,
    };
    let now = Instant::now();
    ctl.on_open(&mut link, &mut rec, now).expect("open");
    assert_eq!(
        link.sent,
        vec![HostMsg::Tare, HostMsg::Start { rate_hz: 100 }]
    );
    // Scans before the acknowledgements are not used.
    let s = board.scan(true);
    ctl.on_bytes(&s, 1, now, &mut rec);
    let acks = [board.status(), board.status()].concat();
    ctl.on_bytes(&acks, 2, now, &mut rec);
    for _ in 0..tare_scans(100) {
        let s = board.scan(false);
        ctl.on_bytes(&s, 3, now, &mut rec);
    }
    assert!(ctl.running());
    assert!(rec.seqs.is_empty());
    (ctl, link, rec, board)
}

#[test]
fn tare_then_start_then_publish_with_contact_events() {
    let (mut ctl, _link, mut rec, mut board) = running();
    let now = Instant::now();
    for press in [false, true, true, false] {
        let s = board.scan(press);
        ctl.on_bytes(&s, 1234, now, &mut rec);
    }
    assert_eq!(rec.seqs.len(), 4);
    assert_eq!(rec.contacts, vec![(2, true), (2, false)]);
    let last = rec.last.expect("a scan");
    assert_eq!(last.host_rx_ns, 1234);
    assert_eq!(last.board_time_us, u64::from(last.seq) * 10_000);
    assert_eq!(last.pads[2].contact, 0);
}

#[test]
fn injected_garbage_loses_only_the_corrupted_frames() {
    let (mut ctl, _link, mut rec, mut board) = running();
    let first = board.seq + 1;
    let mut stream = Vec::new();
    let mut corrupted = Vec::new();
    for k in 0..40u32 {
        let mut frame = board.scan(k % 7 == 3);
        match k % 5 {
            // a flipped byte: CRC or COBS failure
            1 => {
                let at = frame.len() / 3;
                frame[at] ^= 0x5A;
                corrupted.push(board.seq);
            }
            // truncated: the tail and terminator lost
            3 => {
                frame.truncate(frame.len() / 2);
                corrupted.push(board.seq);
            }
            // random bytes (no terminator) glued in front
            4 => stream.extend((1..=37u8).map(|i| i.wrapping_mul(151) | 0x01)),
            _ => {}
        }
        stream.extend(frame);
    }
    // Arrives in reads of odd sizes.
    for chunk in stream.chunks(333) {
        ctl.on_bytes(chunk, 1, Instant::now(), &mut rec);
    }
    let expected: Vec<u32> = (first..first + 40)
        .filter(|s| !corrupted.contains(s))
        .collect();
    assert_eq!(rec.seqs, expected);
    assert!(ctl.link_stats().dropped() >= corrupted.len() as u64);
    let last = rec.last.expect("a scan");
    assert_eq!(u64::from(last.frames_dropped), ctl.link_stats().dropped());
}

#[test]
fn silence_restarts_the_board_and_a_missing_ack_does_not_block_the_tare() {
    let mut ctl = Controller::new(250, ChainConfig::default(), Calibration::unity());
    let mut link = FakeLink::default();
    let mut rec = Recorder::default();
    let t0 = Instant::now();
    ctl.on_open(&mut link, &mut rec, t0).expect("open");
    assert!(
        !ctl.on_tick(&mut link, t0 + Duration::from_millis(500))
            .expect("tick")
    );
    assert!(
        ctl.on_tick(&mut link, t0 + Duration::from_millis(1500))
            .expect("tick")
    );
    assert_eq!(link.sent.last(), Some(&HostMsg::Start { rate_hz: 250 }));
    // No acknowledgement came, yet scans now go into the baseline.
    let mut board = Board {
        enc: Encoder::new(),
        seq: 0,
    };
    let t1 = t0 + Duration::from_millis(2700);
    for _ in 0..tare_scans(250) + 1 {
        let s = board.scan(false);
        ctl.on_bytes(&s, 1, t1, &mut rec);
    }
    assert_eq!(rec.seqs.len(), 1);
    // Scans flowing: no longer silent.
    assert!(
        !ctl.on_tick(&mut link, t1 + Duration::from_millis(100))
            .expect("tick")
    );
}

#[test]
fn reopening_releases_held_contacts() {
    let (mut ctl, mut link, mut rec, mut board) = running();
    let s = board.scan(true);
    ctl.on_bytes(&s, 1, Instant::now(), &mut rec);
    assert_eq!(rec.contacts, vec![(2, true)]);
    ctl.on_open(&mut link, &mut rec, Instant::now())
        .expect("reopen");
    assert_eq!(rec.contacts, vec![(2, true), (2, false)]);
}

#[test]
fn scans_lost_to_a_sequence_gap_are_counted_as_dropped() {
    let (mut ctl, _link, mut rec, mut board) = running();
    let now = Instant::now();
    let s = board.scan(false);
    ctl.on_bytes(&s, 1, now, &mut rec);
    // Three whole scans never arrive (their bytes, terminators included, lost).
    board.seq += 3;
    let s = board.scan(false);
    ctl.on_bytes(&s, 2, now, &mut rec);
    let last = rec.last.as_ref().expect("a scan");
    assert_eq!(
        ctl.link_stats().dropped(),
        0,
        "the decoder saw nothing wrong"
    );
    assert_eq!(last.frames_dropped, 3);
    // A damaged scan is one loss, not two (a decoder drop and a gap).
    let mut bad = board.scan(false);
    let at = bad.len() / 2;
    bad[at] ^= 0x41;
    ctl.on_bytes(&bad, 3, now, &mut rec);
    let s = board.scan(false);
    ctl.on_bytes(&s, 4, now, &mut rec);
    assert_eq!(rec.last.as_ref().expect("a scan").frames_dropped, 4);
}

#[test]
fn a_silent_board_is_published_at_once_as_link_down_without_contact() {
    let (mut ctl, _link, mut rec, mut board) = running();
    let t = Instant::now();
    let s = board.scan(true);
    ctl.on_bytes(&s, 1, t, &mut rec);
    assert_eq!(rec.contacts, vec![(2, true)]);
    assert_eq!(rec.last.as_ref().expect("scan").pads[2].contact, 1);
    assert!(!ctl.link_silent(t + Duration::from_millis(20)));
    // 5 periods of 10 ms without a scan: the link is down.
    let later = t + Duration::from_millis(60);
    assert!(ctl.link_silent(later));
    let published = rec.seqs.len();
    ctl.on_link_down(&mut rec, later);
    assert_eq!(
        rec.seqs.len(),
        published + 1,
        "the loss is published at once"
    );
    let last = rec.last.as_ref().expect("scan");
    assert_eq!(last.link_up, 0);
    assert!(
        last.pads
            .iter()
            .all(|p| p.contact == 0 && p.area_taxels == 0)
    );
    assert_eq!(rec.contacts, vec![(2, true), (2, false)]);
    // Repeated while down, not at every call.
    ctl.on_link_down(&mut rec, later + Duration::from_millis(10));
    assert_eq!(rec.seqs.len(), published + 1);
    ctl.on_link_down(&mut rec, later + Duration::from_millis(150));
    assert_eq!(rec.seqs.len(), published + 2);
    // Scans again: link up, and a contact is an onset again.
    let s = board.scan(true);
    ctl.on_bytes(&s, 2, later + Duration::from_millis(200), &mut rec);
    assert_eq!(rec.last.as_ref().expect("scan").link_up, 1);
    assert_eq!(rec.contacts.last(), Some(&(2, true)));
}
