//! Codec tests: round trips, the CRC check value, and every kind of damage
//! the decoder has to survive.

use super::*;
use proptest::prelude::*;

fn scan(seq: u32) -> BoardMsg {
    let mut pads = [[0u16; PAD_TAXELS]; PADS];
    for (f, pad) in pads.iter_mut().enumerate() {
        for (i, v) in pad.iter_mut().enumerate() {
            // zeros (COBS code bytes), small and 12-bit values
            *v = if (i + f + seq as usize).is_multiple_of(3) {
                0
            } else {
                ((i * 37 + f * 101 + seq as usize * 7) % 4096) as u16
            };
        }
    }
    BoardMsg::Scan {
        seq,
        board_time_us: 1_000_000 + u64::from(seq) * 1000,
        pads,
    }
}

fn frame_of(msg: &BoardMsg) -> Vec<u8> {
    Encoder::new().encode(msg).expect("encode").to_vec()
}

fn decode_all<T: LinkMessage>(dec: &mut Decoder<T>, mut bytes: &[u8]) -> Vec<T> {
    let mut out = Vec::new();
    while let Some(m) = dec.next(&mut bytes) {
        out.push(m);
    }
    out
}

fn seqs(msgs: &[BoardMsg]) -> Vec<u32> {
    msgs.iter()
        .map(|m| match m {
            BoardMsg::Scan { seq, .. } | BoardMsg::Status { seq, .. } => *seq,
        })
        .collect()
}

#[test]
fn crc_is_ibm_3740() {
    assert_eq!(crc16(b"123456789"), 0x29B1);
}

#[test]
fn frame_layout_is_postcard_crc_le_cobs_zero() {
    let msg = HostMsg::Start { rate_hz: 300 };
    let frame = Encoder::new().encode(&msg).expect("encode").to_vec();
    assert_eq!(frame.last(), Some(&0));
    assert!(!frame[..frame.len() - 1].contains(&0));
    let mut decoded = vec![0u8; 64];
    let n = cobs::decode(&frame[..frame.len() - 1], &mut decoded)
        .expect("cobs")
        .frame_size();
    // variant 0, then 300 as a varint (0xAC 0x02), then the CRC LE
    assert_eq!(&decoded[..3], &[0x00, 0xAC, 0x02]);
    assert_eq!(&decoded[3..n], &crc16(&decoded[..3]).to_le_bytes());
}

#[test]
fn every_message_round_trips() {
    let mut enc = Encoder::new();
    let mut dec = Decoder::<BoardMsg>::new();
    let status = BoardMsg::Status {
        seq: 7,
        rate_hz: 1000,
        overruns: u32::MAX,
        fault: fault::OVERRUN,
    };
    let mut full = [[MAX_COUNT; PAD_TAXELS]; PADS];
    full[3][255] = 0;
    let big = BoardMsg::Scan {
        seq: u32::MAX,
        board_time_us: u64::MAX,
        pads: full,
    };
    for msg in [scan(1), status, big] {
        let frame = enc.encode(&msg).expect("encode").to_vec();
        assert!(frame.len() <= MAX_FRAME);
        assert_eq!(decode_all(&mut dec, &frame), vec![msg]);
    }
    let mut hdec = Decoder::<HostMsg>::new();
    for msg in [HostMsg::Start { rate_hz: 1 }, HostMsg::Stop, HostMsg::Tare] {
        let frame = enc.encode(&msg).expect("encode").to_vec();
        assert_eq!(decode_all(&mut hdec, &frame), vec![msg]);
    }
    assert_eq!(dec.stats().dropped(), 0);
}

#[test]
fn a_frame_split_across_reads_decodes_once() {
    let frame = frame_of(&scan(3));
    for cut in [1, 2, 100, frame.len() - 1] {
        let mut dec = Decoder::<BoardMsg>::new();
        assert!(decode_all(&mut dec, &frame[..cut]).is_empty());
        assert_eq!(seqs(&decode_all(&mut dec, &frame[cut..])), vec![3]);
    }
}

#[test]
fn bad_crc_loses_only_that_frame() {
    let mut bad = frame_of(&scan(2));
    bad[40] = if bad[40] == 0x55 { 0x56 } else { 0x55 };
    let stream = [frame_of(&scan(1)), bad, frame_of(&scan(3))].concat();
    let mut dec = Decoder::<BoardMsg>::new();
    assert_eq!(seqs(&decode_all(&mut dec, &stream)), vec![1, 3]);
    assert_eq!(dec.stats().dropped(), 1);
}

#[test]
fn truncated_frame_loses_only_itself() {
    let second = frame_of(&scan(2));
    let stream = [
        frame_of(&scan(1)),
        second[..second.len() / 2].to_vec(),
        frame_of(&scan(3)),
        frame_of(&scan(4)),
    ]
    .concat();
    let mut dec = Decoder::<BoardMsg>::new();
    assert_eq!(seqs(&decode_all(&mut dec, &stream)), vec![1, 3, 4]);
    assert_eq!(dec.stats().dropped(), 1);
    assert_eq!(dec.stats().resynced, 1);
}

#[test]
fn garbage_between_frames_loses_nothing() {
    let garbage: Vec<u8> = (1..=200u8).map(|i| i.wrapping_mul(73) | 1).collect();
    let stream = [frame_of(&scan(1)), garbage, frame_of(&scan(2))].concat();
    let mut dec = Decoder::<BoardMsg>::new();
    assert_eq!(seqs(&decode_all(&mut dec, &stream)), vec![1, 2]);
}

#[test]
fn a_long_run_without_terminator_is_dropped_and_the_next_frame_found() {
    let junk = vec![0xA5u8; 3 * MAX_ENCODED + 17];
    let stream = [junk, frame_of(&scan(9))].concat();
    let mut dec = Decoder::<BoardMsg>::new();
    assert_eq!(seqs(&decode_all(&mut dec, &stream)), vec![9]);
    assert_eq!(dec.stats().oversize, 1);
}

#[test]
fn a_valid_frame_of_another_type_is_a_bad_message() {
    let mut enc = Encoder::new();
    let frame = enc.encode(&(7u8, 300u32)).expect("encode").to_vec();
    let mut dec = Decoder::<HostMsg>::new();
    assert!(decode_all(&mut dec, &frame).is_empty());
    assert_eq!(dec.stats().bad_message, 1);
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]

    #[test]
    fn random_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..8000)) {
        let mut dec = Decoder::<BoardMsg>::new();
        let _ = decode_all(&mut dec, &bytes);
        let mut hdec = Decoder::<HostMsg>::new();
        let _ = decode_all(&mut hdec, &bytes);
    }

    /// Garbage (without 0x00, so it glues onto the next frame) between
    /// frames, and frames split at random read boundaries: every frame
    /// still arrives.
    #[test]
    fn garbage_and_split_reads_lose_no_good_frame(
        gaps in proptest::collection::vec(proptest::collection::vec(1u8..=255, 0..300), 6),
        cuts in proptest::collection::vec(1usize..700, 1..40),
    ) {
        let mut stream = Vec::new();
        for (i, gap) in gaps.iter().enumerate() {
            stream.extend_from_slice(gap);
            stream.extend(frame_of(&scan(i as u32)));
        }
        let mut dec = Decoder::<BoardMsg>::new();
        let mut got = Vec::new();
        let mut rest = &stream[..];
        for cut in cuts.iter().cycle() {
            if rest.is_empty() {
                break;
            }
            let (now, later) = rest.split_at((*cut).min(rest.len()));
            got.extend(decode_all(&mut dec, now));
            rest = later;
        }
        prop_assert_eq!(seqs(&got), (0..6).collect::<Vec<u32>>());
    }
}

#[test]
fn a_taxel_over_4095_with_a_good_crc_is_a_bad_frame() {
    let BoardMsg::Scan {
        board_time_us,
        mut pads,
        ..
    } = scan(5)
    else {
        unreachable!("scan() builds a scan")
    };
    pads[3][200] = 4096;
    let bad = frame_of(&BoardMsg::Scan {
        seq: 5,
        board_time_us,
        pads,
    });
    let good = frame_of(&scan(6));
    let mut dec = Decoder::<BoardMsg>::new();
    let got = decode_all(&mut dec, &[bad, good].concat());
    assert_eq!(seqs(&got), vec![6]);
    assert_eq!(dec.stats().bad_message, 1);
    assert_eq!(dec.stats().bad_crc, 0);
    // The largest 12-bit value is fine.
    pads[3][200] = MAX_COUNT;
    let ok = frame_of(&BoardMsg::Scan {
        seq: 7,
        board_time_us,
        pads,
    });
    assert_eq!(seqs(&decode_all(&mut dec, &ok)), vec![7]);
}

/// The variant index of a board message (exhaustive: a new variant must be
/// added here, and then to `LinkMessage::VARIANTS`).
fn board_variant(m: &BoardMsg) -> u8 {
    match m {
        BoardMsg::Scan { .. } => 0,
        BoardMsg::Status { .. } => 1,
    }
}

/// The variant index of a host message (exhaustive, as above).
fn host_variant(m: &HostMsg) -> u8 {
    match m {
        HostMsg::Start { .. } => 0,
        HostMsg::Stop => 1,
        HostMsg::Tare => 2,
    }
}

#[test]
fn every_message_starts_with_its_variant_index_below_the_variant_count() {
    let board = [
        BoardMsg::Scan {
            seq: 1,
            board_time_us: 2,
            pads: [[7; PAD_TAXELS]; PADS],
        },
        BoardMsg::Status {
            seq: 1,
            rate_hz: 100,
            overruns: 0,
            fault: 0,
        },
    ];
    for m in &board {
        let bytes = postcard::to_allocvec(m).expect("serialize");
        assert_eq!(bytes[0], board_variant(m));
        assert!(bytes[0] < BoardMsg::VARIANTS);
    }
    assert_eq!(usize::from(BoardMsg::VARIANTS), board.len());
    let host = [
        HostMsg::Start { rate_hz: 100 },
        HostMsg::Stop,
        HostMsg::Tare,
    ];
    for m in &host {
        let bytes = postcard::to_allocvec(m).expect("serialize");
        assert_eq!(bytes[0], host_variant(m));
        assert!(bytes[0] < HostMsg::VARIANTS);
    }
    assert_eq!(usize::from(HostMsg::VARIANTS), host.len());
}
