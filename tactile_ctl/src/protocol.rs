//! The tactile link's wire format (docs/protocols.md §2), shared by tactile_ctl
//! and the board emulator in hw_emu: postcard-serialized messages followed by
//! a CRC-16/IBM-3740 (little-endian) of the serialized bytes, COBS-encoded
//! and ended by a 0x00 byte.
//!
//! [`Decoder`] turns an arbitrary byte stream into messages without ever
//! allocating or panicking. Whatever arrives — a bad CRC, a bad COBS block, a
//! truncated frame, random bytes between frames, a frame split across reads —
//! it counts the damage in [`DecoderStats`] and resynchronizes. A frame that
//! fails to decode from its first byte is searched for a valid frame that
//! starts later in it (garbage glued in front of a good frame, or the head of
//! a frame whose tail was lost), so that only the damaged frame is lost, not
//! the good one that follows it.

use serde::{Deserialize, Serialize, de::DeserializeOwned};

/// Pads on the board (one per fingertip).
pub const PADS: usize = shm_layout::FINGERS;
/// Taxels per pad (16×16, row-major: taxel (r, c) at 16r + c).
pub const PAD_TAXELS: usize = shm_layout::tactile::PAD_SIDE * shm_layout::tactile::PAD_SIDE;
/// Largest A/D value (12 bits).
pub const MAX_COUNT: u16 = 4095;
/// Default scan rate of the board (Hz).
pub const DEFAULT_RATE_HZ: u16 = 100;
/// Scan rates the board supports (Hz).
pub const RATE_RANGE_HZ: core::ops::RangeInclusive<u16> = 1..=1000;

/// The raw images of one scan: `pads[finger][16r + c]`, A/D counts.
pub type RawPads = [[u16; PAD_TAXELS]; PADS];

/// Board status faults (`Status::fault`).
pub mod fault {
    /// No fault.
    pub const NONE: u8 = 0;
    /// The last `Start` asked for a rate outside 1..=1000 Hz; the board
    /// clamped it.
    pub const RATE_CLAMPED: u8 = 1;
    /// The board could not send a scan in time (the host is not reading).
    pub const OVERRUN: u8 = 2;
}

/// Messages from the board to the host.
// A scan is carried by value on purpose: boxing it would allocate per scan.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub enum BoardMsg {
    /// One scan of all four pads.
    Scan {
        /// Scan sequence number (wraps).
        seq: u32,
        /// The board's clock at the scan, µs.
        board_time_us: u64,
        /// The images, A/D counts 0..4095.
        #[serde(with = "pads_serde")]
        pads: RawPads,
    },
    /// Board state; sent after every command and once a second.
    Status {
        /// Sequence number of the last scan.
        seq: u32,
        /// Scan rate in force, Hz (0 while stopped).
        rate_hz: u16,
        /// Scans the board could not send in time since power-up.
        overruns: u32,
        /// A [`fault`] code.
        fault: u8,
    },
}

/// Messages from the host to the board.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum HostMsg {
    /// Start scanning at `rate_hz` (1..=1000).
    Start {
        /// Scan rate, Hz.
        rate_hz: u16,
    },
    /// Stop scanning.
    Stop,
    /// Re-zero the board's per-taxel offsets from the current readings.
    Tare,
}

/// A message type of the link: postcard writes an enum's variant index as
/// its first byte, so a frame whose first decoded byte is not below
/// [`LinkMessage::VARIANTS`] cannot be one, and the decoder's
/// resynchronizing search skips it without decoding the frame.
pub trait LinkMessage: DeserializeOwned {
    /// Number of variants of the message enum.
    const VARIANTS: u8;
}

impl LinkMessage for BoardMsg {
    const VARIANTS: u8 = 2;
}

impl LinkMessage for HostMsg {
    const VARIANTS: u8 = 3;
}

/// Largest serialized message plus CRC: a `Scan` with every u16 at its
/// longest varint (3 bytes), the variant, seq and time varints, the CRC.
pub const MAX_PAYLOAD: usize = 1 + 5 + 10 + 3 * PADS * PAD_TAXELS + 2;
/// Largest COBS-encoded frame, without its 0x00 terminator.
pub const MAX_ENCODED: usize = cobs::max_encoding_length(MAX_PAYLOAD);
/// Largest frame on the wire, terminator included.
pub const MAX_FRAME: usize = MAX_ENCODED + 1;

const CRC: crc::Crc<u16> = crc::Crc::<u16>::new(&crc::CRC_16_IBM_3740);

/// CRC-16/IBM-3740 of `bytes`.
pub fn crc16(bytes: &[u8]) -> u16 {
    CRC.checksum(bytes)
}

/// Failures to encode a message.
#[derive(Debug, thiserror::Error)]
pub enum EncodeError {
    /// postcard could not serialize the message into the frame buffer (a
    /// message bigger than [`MAX_PAYLOAD`]; a bug, not an input error).
    #[error("tactile link: message does not fit a frame: {0}")]
    Serialize(postcard::Error),
}

/// Turns messages into wire frames in preallocated buffers.
#[derive(Debug)]
pub struct Encoder {
    payload: Box<[u8; MAX_PAYLOAD]>,
    frame: Box<[u8; MAX_FRAME]>,
}

impl Default for Encoder {
    fn default() -> Self {
        Self::new()
    }
}

impl Encoder {
    /// An encoder with its buffers allocated.
    pub fn new() -> Self {
        Self {
            payload: Box::new([0; MAX_PAYLOAD]),
            frame: Box::new([0; MAX_FRAME]),
        }
    }

    /// The frame of `msg`, 0x00 terminator included. Never allocates.
    pub fn encode<T: Serialize>(&mut self, msg: &T) -> Result<&[u8], EncodeError> {
        let body = postcard::to_slice(msg, &mut self.payload[..MAX_PAYLOAD - 2])
            .map_err(EncodeError::Serialize)?
            .len();
        let crc = crc16(&self.payload[..body]);
        self.payload[body..body + 2].copy_from_slice(&crc.to_le_bytes());
        let n = cobs::encode(&self.payload[..body + 2], &mut self.frame[..MAX_ENCODED]);
        self.frame[n] = 0;
        Ok(&self.frame[..=n])
    }
}

/// What the decoder has seen since it was created.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct DecoderStats {
    /// Messages decoded.
    pub frames_ok: u64,
    /// Frames dropped because their COBS encoding was invalid.
    pub bad_cobs: u64,
    /// Frames dropped because their CRC did not match.
    pub bad_crc: u64,
    /// Frames with a good CRC whose content was no valid message (taxel
    /// values over [`MAX_COUNT`] included).
    pub bad_message: u64,
    /// Runs of bytes longer than any frame without a terminator, dropped.
    pub oversize: u64,
    /// Good frames recovered from behind garbage or a truncated frame.
    pub resynced: u64,
    /// Bytes fed in.
    pub bytes: u64,
}

impl DecoderStats {
    /// Frames (or runs of garbage) dropped, all causes.
    pub fn dropped(&self) -> u64 {
        self.bad_cobs + self.bad_crc + self.bad_message + self.oversize
    }
}

/// Why one candidate frame failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Reject {
    Cobs,
    Crc,
    Message,
}

/// A streaming frame decoder for messages of type `T` (see the module
/// documentation). It holds up to two frames' worth of raw bytes in a
/// preallocated buffer.
#[derive(Debug)]
pub struct Decoder<T> {
    /// Encoded bytes of the frame being received (no zeros in it).
    raw: Box<[u8; 2 * MAX_ENCODED]>,
    len: usize,
    /// Whether bytes of the frame being received were dropped for length.
    shifted: bool,
    decoded: Box<[u8; MAX_ENCODED]>,
    /// For the resynchronizing search: whether the COBS block chain starting
    /// at each position ends exactly at the end of the buffer.
    chain_ok: Box<[bool; 2 * MAX_ENCODED]>,
    stats: DecoderStats,
    _msg: core::marker::PhantomData<fn() -> T>,
}

impl<T: LinkMessage> Default for Decoder<T> {
    fn default() -> Self {
        Self::new()
    }
}

impl<T: LinkMessage> Decoder<T> {
    /// A decoder with its buffers allocated.
    pub fn new() -> Self {
        Self {
            raw: Box::new([0; 2 * MAX_ENCODED]),
            len: 0,
            shifted: false,
            decoded: Box::new([0; MAX_ENCODED]),
            chain_ok: Box::new([false; 2 * MAX_ENCODED]),
            stats: DecoderStats::default(),
            _msg: core::marker::PhantomData,
        }
    }

    /// Counters so far.
    pub fn stats(&self) -> &DecoderStats {
        &self.stats
    }

    /// Forgets a partly received frame (after the port was reopened).
    pub fn reset(&mut self) {
        self.len = 0;
        self.shifted = false;
    }

    /// Consumes bytes from the front of `input` until one message is
    /// complete (returned, with `input` advanced past its terminator) or
    /// `input` is exhausted (`None`). Call it again while it returns `Some`.
    pub fn next(&mut self, input: &mut &[u8]) -> Option<T> {
        while let Some((&b, rest)) = input.split_first() {
            *input = rest;
            self.stats.bytes += 1;
            if b != 0 {
                if self.len == self.raw.len() {
                    // No frame is longer than MAX_ENCODED, so one that ends
                    // later starts in the second half: drop the first.
                    self.raw.copy_within(MAX_ENCODED.., 0);
                    self.len -= MAX_ENCODED;
                    if !self.shifted {
                        self.stats.oversize += 1;
                    }
                    self.shifted = true;
                }
                self.raw[self.len] = b;
                self.len += 1;
                continue;
            }
            let n = core::mem::take(&mut self.len);
            let shifted = core::mem::take(&mut self.shifted);
            if n == 0 {
                continue; // an empty frame (0x00 0x00) is no error
            }
            if let Some(msg) = self.frame(n, shifted) {
                return Some(msg);
            }
        }
        None
    }

    /// Decodes the `n` raw bytes of a completed frame; `shifted` if its
    /// head was dropped for length (already counted as oversize).
    fn frame(&mut self, n: usize, shifted: bool) -> Option<T> {
        if !shifted {
            match self.candidate(0, n) {
                Ok(msg) => {
                    self.stats.frames_ok += 1;
                    return Some(msg);
                }
                Err(Reject::Cobs) => self.stats.bad_cobs += 1,
                Err(Reject::Crc) => self.stats.bad_crc += 1,
                Err(Reject::Message) => self.stats.bad_message += 1,
            }
        }
        // Search for a good frame starting later: only starts whose COBS
        // block chain ends exactly at n can be one.
        for p in (0..n).rev() {
            let code = self.raw[p] as usize;
            self.chain_ok[p] = p + code == n || (p + code < n && self.chain_ok[p + code]);
        }
        let from = n.saturating_sub(MAX_ENCODED).max(1);
        for p in from..n {
            if !self.chain_ok[p] || !self.may_start_message(p) {
                continue;
            }
            if let Ok(msg) = self.candidate(p, n) {
                self.stats.frames_ok += 1;
                self.stats.resynced += 1;
                return Some(msg);
            }
        }
        None
    }

    /// Whether a frame starting at `raw[p]` can decode to a message: its
    /// first decoded byte (the variant index) is below `T::VARIANTS`. A
    /// COBS code of 1 decodes to a zero first, variant 0. On line noise
    /// this leaves about one start in a hundred to decode, which keeps the
    /// search over a long corrupt frame from costing a decode per byte.
    fn may_start_message(&self, p: usize) -> bool {
        match self.raw[p] {
            1 => true,
            _ => self.raw.get(p + 1).is_some_and(|&b| b < T::VARIANTS),
        }
    }

    /// Tries `raw[start..end]` as one whole frame.
    fn candidate(&mut self, start: usize, end: usize) -> Result<T, Reject> {
        let size = cobs::decode(&self.raw[start..end], &mut self.decoded[..])
            .map_err(|_| Reject::Cobs)?
            .frame_size();
        if size < 3 {
            return Err(Reject::Cobs);
        }
        let (body, crc) = self.decoded[..size].split_at(size - 2);
        if crc16(body).to_le_bytes() != [crc[0], crc[1]] {
            return Err(Reject::Crc);
        }
        match postcard::take_from_bytes::<T>(body) {
            Ok((msg, [])) => Ok(msg),
            _ => Err(Reject::Message),
        }
    }
}

/// Serde for the 4 × 256 taxel array (serde derives stop at 32 elements):
/// written as a tuple of 1024 values, which postcard lays out as the values
/// in order, exactly as `[[u16; 256]; 4]` would be.
mod pads_serde {
    use super::{MAX_COUNT, PAD_TAXELS, PADS, RawPads};
    use serde::de::{Error, SeqAccess, Visitor};
    use serde::ser::SerializeTuple;
    use serde::{Deserializer, Serializer};

    pub fn serialize<S: Serializer>(pads: &RawPads, s: S) -> Result<S::Ok, S::Error> {
        let mut t = s.serialize_tuple(PADS * PAD_TAXELS)?;
        for v in pads.iter().flatten() {
            t.serialize_element(v)?;
        }
        t.end()
    }

    struct PadsVisitor;

    impl<'de> Visitor<'de> for PadsVisitor {
        type Value = RawPads;

        fn expecting(&self, f: &mut core::fmt::Formatter) -> core::fmt::Result {
            write!(f, "{} taxel values", PADS * PAD_TAXELS)
        }

        fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<RawPads, A::Error> {
            let mut pads = [[0u16; PAD_TAXELS]; PADS];
            for (i, v) in pads.iter_mut().flatten().enumerate() {
                *v = seq
                    .next_element()?
                    .ok_or_else(|| A::Error::invalid_length(i, &self))?;
                // 12-bit A/D: a larger value is a broken frame (counted as
                // `bad_message`), however good its CRC.
                if *v > MAX_COUNT {
                    return Err(A::Error::custom(format_args!(
                        "taxel {i}: {v} is over the 12-bit maximum {MAX_COUNT}"
                    )));
                }
            }
            Ok(pads)
        }
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<RawPads, D::Error> {
        d.deserialize_tuple(PADS * PAD_TAXELS, PadsVisitor)
    }
}

#[cfg(test)]
mod tests;
