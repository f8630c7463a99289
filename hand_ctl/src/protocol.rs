//! The hand bus wire format (docs/protocols.md §1): every frame the host and the
//! four finger nodes exchange, encoded and decoded in one place. The finger
//! node emulator in hw_emu uses this same code, so both sides of the bus are
//! exercised by every test.
//!
//! Values travel as fixed-point integers (angles 1e-4 rad in i16, tendon
//! forces 0.01 N in u16). A value outside what the field can carry is clamped
//! to the nearest representable value and the clamp is reported in
//! [`Encoded::clamped`]: a wrapped angle would send a finger the wrong way.
//! NaN encodes as 0 and counts as clamped.

use crate::bus::CanFrame;

/// Fingers on the bus (0 thumb … 3 ring), one node each.
pub const FINGERS: usize = shm_layout::FINGERS;
/// Joints per finger.
pub const JOINTS: usize = shm_layout::JOINTS_PER_FINGER;

/// SYNC (host → all): u16 cycle counter.
pub const ID_SYNC: u32 = 0x080;
/// POSITION_CMD base (host → finger f at `0x100 + f`).
pub const ID_POSITION_CMD: u32 = 0x100;
/// CONTROL base (host → finger f at `0x110 + f`).
pub const ID_CONTROL: u32 = 0x110;
/// JOINT_STATE base (finger f → host at `0x180 + f`).
pub const ID_JOINT_STATE: u32 = 0x180;
/// FLEXOR_FORCE base (`0x190 + f`).
pub const ID_FLEXOR_FORCE: u32 = 0x190;
/// EXTENSOR_FORCE base (`0x1A0 + f`).
pub const ID_EXTENSOR_FORCE: u32 = 0x1A0;
/// STATUS base (`0x700 + f`).
pub const ID_STATUS: u32 = 0x700;

/// Angle resolution on the wire, rad per count.
pub const RAD_PER_COUNT: f64 = 1e-4;
/// Tendon force resolution on the wire, N per count.
pub const NEWTON_PER_COUNT: f64 = 0.01;

/// CONTROL mode byte.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NodeMode {
    /// No servo torque; the joints are free.
    Relaxed = 0,
    /// Servo to the newest POSITION_CMD.
    Servo = 1,
    /// Hold the measured position.
    Hold = 2,
}

impl NodeMode {
    /// The mode carried by a CONTROL byte.
    pub fn from_u8(b: u8) -> Option<Self> {
        match b {
            0 => Some(Self::Relaxed),
            1 => Some(Self::Servo),
            2 => Some(Self::Hold),
            _ => None,
        }
    }
}

/// STATUS state byte values.
pub mod node_state {
    /// Booting.
    pub const BOOT: u8 = 0;
    /// Relaxed.
    pub const RELAXED: u8 = 1;
    /// Position servo.
    pub const SERVO: u8 = 2;
    /// Holding the measured position.
    pub const HOLD: u8 = 3;
    /// Faulted.
    pub const FAULT: u8 = 0x80;
}

/// STATUS fault bits.
pub mod fault_bit {
    /// No POSITION_CMD for 50 ms in servo mode.
    pub const COMMAND_TIMEOUT: u8 = 1 << 0;
    /// A tendon force over the node's limit.
    pub const OVER_FORCE: u8 = 1 << 1;
    /// A command outside the joint limits.
    pub const JOINT_LIMIT: u8 = 1 << 2;
    /// Over-temperature.
    pub const OVER_TEMPERATURE: u8 = 1 << 3;
}

/// One of the three state frames each node answers SYNC with.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum StateFrame {
    /// JOINT_STATE.
    Joint = 1 << 0,
    /// FLEXOR_FORCE.
    Flexor = 1 << 1,
    /// EXTENSOR_FORCE.
    Extensor = 1 << 2,
}

/// Which state frames of the current cycle have arrived, per node: the
/// host's bookkeeping between a SYNC and its deadline.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct StateFrames([u8; FINGERS]);

impl StateFrames {
    /// State frames each node sends per SYNC.
    pub const PER_NODE: u32 = 3;
    const ALL: u8 = StateFrame::Joint as u8 | StateFrame::Flexor as u8 | StateFrame::Extensor as u8;

    /// None arrived (a new cycle).
    pub const fn none() -> Self {
        Self([0; FINGERS])
    }
    /// Frame `kind` of node `f` arrived (a finger beyond the hand is ignored).
    pub fn arrived(&mut self, f: usize, kind: StateFrame) {
        if let Some(g) = self.0.get_mut(f) {
            *g |= kind as u8;
        }
    }
    /// Whether frame `kind` of node `f` arrived.
    pub fn has(&self, f: usize, kind: StateFrame) -> bool {
        self.0.get(f).is_some_and(|g| g & kind as u8 != 0)
    }
    /// Whether all three of node `f`'s frames arrived.
    pub fn complete(&self, f: usize) -> bool {
        self.0.get(f) == Some(&Self::ALL)
    }
    /// Whether every node's frames all arrived.
    pub fn all_complete(&self) -> bool {
        self.0 == [Self::ALL; FINGERS]
    }
    /// Whether none of node `f`'s frames arrived.
    pub fn silent(&self, f: usize) -> bool {
        self.0.get(f).is_none_or(|g| *g == 0)
    }
    /// How many of node `f`'s frames are missing.
    pub fn missing(&self, f: usize) -> u32 {
        Self::PER_NODE - self.0.get(f).map_or(0, |g| g.count_ones())
    }
}

/// One message of the hand bus, in engineering units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Message {
    /// Opens a servo cycle.
    Sync {
        /// Cycle counter (wraps).
        counter: u16,
    },
    /// Joint targets for one finger, rad.
    PositionCmd {
        finger: u8,
        target_rad: [f64; JOINTS],
    },
    /// Mode change for one finger.
    Control {
        finger: u8,
        mode: NodeMode,
        /// Clear latched fault bits.
        clear_faults: bool,
    },
    /// Measured joint angles, rad.
    JointState {
        finger: u8,
        angle_rad: [f64; JOINTS],
    },
    /// Flexor tendon forces, N.
    FlexorForce { finger: u8, force_n: [f64; JOINTS] },
    /// Extensor tendon forces, N.
    ExtensorForce { finger: u8, force_n: [f64; JOINTS] },
    /// Node status.
    Status {
        finger: u8,
        /// [`node_state`] byte.
        state: u8,
        /// [`fault_bit`] bits.
        fault_bits: u8,
        temperature_c: u8,
        counter: u8,
    },
}

/// An encoded frame and how many of its values had to be clamped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Encoded {
    /// The frame.
    pub frame: CanFrame,
    /// Values moved into the field's range (0 when everything fit).
    pub clamped: u8,
}

/// Why a frame is not a hand-bus message.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    /// The identifier is not one of the hand bus.
    #[error("CAN id {0:#05x} is not a hand-bus frame")]
    UnknownId(u32),
    /// Extended, remote or error frames never appear on the hand bus.
    #[error("CAN id word {0:#010x}: extended, remote or error frame on the hand bus")]
    NotStandardData(u32),
    /// The data length does not match the frame type.
    #[error("frame {id:#05x} has {len} data bytes, expected {expected}")]
    BadLength { id: u32, len: u8, expected: u8 },
    /// A CONTROL frame with a mode byte that names no mode.
    #[error("CONTROL frame with unknown mode {0}")]
    BadMode(u8),
}

fn to_i16(x: f64, per_count: f64, clamped: &mut u8) -> i16 {
    if x.is_nan() {
        *clamped += 1;
        return 0;
    }
    let c = (x / per_count).round();
    if c > f64::from(i16::MAX) {
        *clamped += 1;
        i16::MAX
    } else if c < f64::from(i16::MIN) {
        *clamped += 1;
        i16::MIN
    } else {
        c as i16
    }
}

fn to_u16(x: f64, per_count: f64, clamped: &mut u8) -> u16 {
    if x.is_nan() {
        *clamped += 1;
        return 0;
    }
    let c = (x / per_count).round();
    if c > f64::from(u16::MAX) {
        *clamped += 1;
        u16::MAX
    } else if c < 0.0 {
        *clamped += 1;
        0
    } else {
        c as u16
    }
}

fn finger_id(base: u32, finger: u8, clamped: &mut u8) -> u32 {
    if usize::from(finger) >= FINGERS {
        *clamped += 1;
        base + FINGERS as u32 - 1
    } else {
        base + u32::from(finger)
    }
}

fn quad_i16(v: &[f64; JOINTS], clamped: &mut u8) -> [u8; 8] {
    let mut d = [0u8; 8];
    for (i, x) in v.iter().enumerate() {
        d[2 * i..2 * i + 2].copy_from_slice(&to_i16(*x, RAD_PER_COUNT, clamped).to_le_bytes());
    }
    d
}

fn quad_u16(v: &[f64; JOINTS], clamped: &mut u8) -> [u8; 8] {
    let mut d = [0u8; 8];
    for (i, x) in v.iter().enumerate() {
        d[2 * i..2 * i + 2].copy_from_slice(&to_u16(*x, NEWTON_PER_COUNT, clamped).to_le_bytes());
    }
    d
}

/// Encodes a message. Out-of-range values (and a finger index over 3) are
/// clamped and counted in [`Encoded::clamped`], never wrapped.
pub fn encode(msg: &Message) -> Encoded {
    let mut clamped = 0u8;
    let frame = match *msg {
        Message::Sync { counter } => CanFrame::new(ID_SYNC, &counter.to_le_bytes()),
        Message::PositionCmd { finger, target_rad } => {
            let id = finger_id(ID_POSITION_CMD, finger, &mut clamped);
            CanFrame::new(id, &quad_i16(&target_rad, &mut clamped))
        }
        Message::Control {
            finger,
            mode,
            clear_faults,
        } => {
            let id = finger_id(ID_CONTROL, finger, &mut clamped);
            CanFrame::new(id, &[mode as u8, u8::from(clear_faults)])
        }
        Message::JointState { finger, angle_rad } => {
            let id = finger_id(ID_JOINT_STATE, finger, &mut clamped);
            CanFrame::new(id, &quad_i16(&angle_rad, &mut clamped))
        }
        Message::FlexorForce { finger, force_n } => {
            let id = finger_id(ID_FLEXOR_FORCE, finger, &mut clamped);
            CanFrame::new(id, &quad_u16(&force_n, &mut clamped))
        }
        Message::ExtensorForce { finger, force_n } => {
            let id = finger_id(ID_EXTENSOR_FORCE, finger, &mut clamped);
            CanFrame::new(id, &quad_u16(&force_n, &mut clamped))
        }
        Message::Status {
            finger,
            state,
            fault_bits,
            temperature_c,
            counter,
        } => {
            let id = finger_id(ID_STATUS, finger, &mut clamped);
            CanFrame::new(id, &[state, fault_bits, temperature_c, counter])
        }
    };
    Encoded { frame, clamped }
}

fn read_i16s(d: &[u8]) -> [f64; JOINTS] {
    core::array::from_fn(|i| {
        f64::from(i16::from_le_bytes([d[2 * i], d[2 * i + 1]])) * RAD_PER_COUNT
    })
}

fn read_u16s(d: &[u8]) -> [f64; JOINTS] {
    core::array::from_fn(|i| {
        f64::from(u16::from_le_bytes([d[2 * i], d[2 * i + 1]])) * NEWTON_PER_COUNT
    })
}

/// Decodes a hand-bus frame.
pub fn decode(frame: &CanFrame) -> Result<Message, DecodeError> {
    if frame.id & !CanFrame::SFF_MASK != 0 {
        return Err(DecodeError::NotStandardData(frame.id));
    }
    let id = frame.id;
    let d = frame.data();
    let need = |expected: u8| {
        if frame.len == expected {
            Ok(())
        } else {
            Err(DecodeError::BadLength {
                id,
                len: frame.len,
                expected,
            })
        }
    };
    let base = id & !0xF;
    let finger = (id & 0xF) as u8;
    if id == ID_SYNC {
        need(2)?;
        return Ok(Message::Sync {
            counter: u16::from_le_bytes([d[0], d[1]]),
        });
    }
    if usize::from(finger) >= FINGERS {
        return Err(DecodeError::UnknownId(id));
    }
    match base {
        ID_POSITION_CMD => {
            need(8)?;
            Ok(Message::PositionCmd {
                finger,
                target_rad: read_i16s(d),
            })
        }
        ID_CONTROL => {
            need(2)?;
            let mode = NodeMode::from_u8(d[0]).ok_or(DecodeError::BadMode(d[0]))?;
            Ok(Message::Control {
                finger,
                mode,
                clear_faults: d[1] & 1 != 0,
            })
        }
        ID_JOINT_STATE => {
            need(8)?;
            Ok(Message::JointState {
                finger,
                angle_rad: read_i16s(d),
            })
        }
        ID_FLEXOR_FORCE => {
            need(8)?;
            Ok(Message::FlexorForce {
                finger,
                force_n: read_u16s(d),
            })
        }
        ID_EXTENSOR_FORCE => {
            need(8)?;
            Ok(Message::ExtensorForce {
                finger,
                force_n: read_u16s(d),
            })
        }
        ID_STATUS => {
            need(4)?;
            Ok(Message::Status {
                finger,
                state: d[0],
                fault_bits: d[1],
                temperature_c: d[2],
                counter: d[3],
            })
        }
        _ => Err(DecodeError::UnknownId(id)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn rad4() -> impl Strategy<Value = [f64; 4]> {
        prop::array::uniform4(any::<i16>()).prop_map(|a| a.map(|c| f64::from(c) * RAD_PER_COUNT))
    }
    fn force4() -> impl Strategy<Value = [f64; 4]> {
        prop::array::uniform4(any::<u16>()).prop_map(|a| a.map(|c| f64::from(c) * NEWTON_PER_COUNT))
    }
    fn mode() -> impl Strategy<Value = NodeMode> {
        prop_oneof![
            Just(NodeMode::Relaxed),
            Just(NodeMode::Servo),
            Just(NodeMode::Hold)
        ]
    }

    fn message() -> impl Strategy<Value = Message> {
        let f = 0u8..4;
        prop_oneof![
            any::<u16>().prop_map(|counter| Message::Sync { counter }),
            (f.clone(), rad4())
                .prop_map(|(finger, target_rad)| Message::PositionCmd { finger, target_rad }),
            (f.clone(), mode(), any::<bool>()).prop_map(|(finger, mode, clear_faults)| {
                Message::Control {
                    finger,
                    mode,
                    clear_faults,
                }
            }),
            (f.clone(), rad4())
                .prop_map(|(finger, angle_rad)| Message::JointState { finger, angle_rad }),
            (f.clone(), force4())
                .prop_map(|(finger, force_n)| Message::FlexorForce { finger, force_n }),
            (f.clone(), force4())
                .prop_map(|(finger, force_n)| Message::ExtensorForce { finger, force_n }),
            (f, any::<u8>(), any::<u8>(), any::<u8>(), any::<u8>()).prop_map(
                |(finger, state, fault_bits, temperature_c, counter)| Message::Status {
                    finger,
                    state,
                    fault_bits,
                    temperature_c,
                    counter
                }
            ),
        ]
    }

    proptest! {
        #[test]
        fn decode_inverts_encode(msg in message()) {
            let e = encode(&msg);
            prop_assert_eq!(e.clamped, 0);
            prop_assert_eq!(decode(&e.frame), Ok(msg));
        }

        #[test]
        fn out_of_range_angles_clamp_never_wrap(x in prop::num::f64::ANY, finger in 0u8..4) {
            let msg = Message::PositionCmd { finger, target_rad: [x, 0.0, -x, 1.0] };
            let e = encode(&msg);
            let Ok(Message::PositionCmd { target_rad, .. }) = decode(&e.frame) else {
                return Err(TestCaseError::fail("not a position command"));
            };
            let limit = f64::from(i16::MAX) * RAD_PER_COUNT;
            let in_range = x.abs() <= limit + 0.5 * RAD_PER_COUNT;
            if x.is_nan() {
                prop_assert_eq!(e.clamped, 2);
                prop_assert_eq!(target_rad[0], 0.0);
            } else if in_range {
                prop_assert!((target_rad[0] - x).abs() <= 0.5 * RAD_PER_COUNT + 1e-12);
                prop_assert!((target_rad[2] + x).abs() <= 0.5 * RAD_PER_COUNT + 1e-12);
            } else {
                prop_assert!(e.clamped >= 1);
                // Same sign as asked, at the end of the range: clamped, not wrapped.
                prop_assert_eq!(target_rad[0].signum(), x.signum());
                prop_assert!(target_rad[0].abs() >= limit - RAD_PER_COUNT);
                prop_assert_eq!(target_rad[2].signum(), -x.signum());
            }
        }

        #[test]
        fn out_of_range_forces_clamp(x in -1e6f64..1e6) {
            let e = encode(&Message::FlexorForce { finger: 2, force_n: [x; 4] });
            let Ok(Message::FlexorForce { force_n, .. }) = decode(&e.frame) else {
                return Err(TestCaseError::fail("not a force frame"));
            };
            let max = f64::from(u16::MAX) * NEWTON_PER_COUNT;
            if x < -0.005 {
                prop_assert_eq!(e.clamped, 4);
                prop_assert_eq!(force_n[0], 0.0);
            } else if x > max + 0.005 {
                prop_assert_eq!(e.clamped, 4);
                prop_assert_eq!(force_n[0], max);
            } else {
                prop_assert!((force_n[0] - x).abs() <= 0.005 + 1e-9);
            }
        }

        #[test]
        fn arbitrary_frames_never_panic(id in 0u32..0x800, len in 0u8..=8, data in any::<[u8; 8]>()) {
            let mut frame = CanFrame::new(id, &data[..usize::from(len)]);
            frame.len = len;
            let _ = decode(&frame);
        }
    }

    #[test]
    fn bad_finger_index_is_clamped_and_reported() {
        let e = encode(&Message::Status {
            finger: 9,
            state: 1,
            fault_bits: 0,
            temperature_c: 30,
            counter: 0,
        });
        assert_eq!(e.clamped, 1);
        assert_eq!(e.frame.id, ID_STATUS + 3);
    }

    #[test]
    fn wrong_lengths_and_ids_are_rejected() {
        assert_eq!(
            decode(&CanFrame::new(ID_JOINT_STATE, &[0; 6])),
            Err(DecodeError::BadLength {
                id: ID_JOINT_STATE,
                len: 6,
                expected: 8
            })
        );
        assert_eq!(
            decode(&CanFrame::new(0x105, &[0; 8])),
            Err(DecodeError::UnknownId(0x105))
        );
        assert_eq!(
            decode(&CanFrame::new(0x300, &[0; 8])),
            Err(DecodeError::UnknownId(0x300))
        );
        assert_eq!(
            decode(&CanFrame::new(ID_CONTROL, &[7, 0])),
            Err(DecodeError::BadMode(7))
        );
        let ext = CanFrame::new(CanFrame::EFF_FLAG | ID_SYNC, &[0, 0]);
        assert!(matches!(decode(&ext), Err(DecodeError::NotStandardData(_))));
    }

    #[test]
    fn wire_layout_is_little_endian_fixed_point() {
        let e = encode(&Message::JointState {
            finger: 1,
            angle_rad: [0.0001, -0.0001, 1.0, 0.0],
        });
        assert_eq!(e.frame.id, 0x181);
        assert_eq!(e.frame.data(), &[1, 0, 0xFF, 0xFF, 0x10, 0x27, 0, 0]);
    }
}
