//! The VAL-II link's wire formats, shared by the bridge and the emulated
//! controller (docs/protocols.md §3): the monitor's error lines, the text of
//! `WHERE` and `STATUS`, locations (`name X Y Z O A T`), and the binary
//! packets of the real-time path mode with their checksums.
//!
//! Units on the wire: mm and degrees in text; the path-mode status pose in
//! 0.1 mm and 0.01°, the correction increments in 0.01 mm and 0.001°.

use nalgebra::Isometry3;

use crate::puma560;

/// The monitor prompt, printed at the start of a line when the controller is ready.
pub const PROMPT: u8 = b'.';
/// Path-mode status packet header (controller → host).
pub const STATUS_HEADER: u8 = 0x05;
/// Path-mode correction packet header (host → controller).
pub const CORRECTION_HEADER: u8 = 0x02;
/// Host → controller: leave the path mode.
pub const LEAVE: u8 = 0x04;
/// Length of a status or correction packet, bytes.
pub const PACKET_LEN: usize = 15;
/// The path-mode cycle, ms.
pub const ALTER_CYCLE_MS: u64 = 28;
/// Cycles without a good correction after which the controller leaves the mode.
pub const ALTER_MISSED_LIMIT: u32 = 10;

/// Checks text that goes to the monitor as (part of) one command line: only
/// printable ASCII (0x20–0x7e). A CR or LF would end the line early and
/// smuggle the rest in as a second command; other control bytes are line
/// noise to the controller. `what` names the field in the error.
pub fn check_line_text(what: &str, text: &str) -> Result<(), String> {
    match text
        .bytes()
        .enumerate()
        .find(|(_, b)| !(0x20..=0x7e).contains(b))
    {
        None => Ok(()),
        Some((i, b)) => Err(format!(
            "{what}: byte {b:#04x} at offset {i} is not printable ASCII (0x20–0x7e): \
             {text:?}; a monitor command is one line of printable text, nothing was sent"
        )),
    }
}

/// An error line of the monitor (`*Location out of range*`).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ControllerError {
    /// No program or location of that name is stored.
    #[error("*Undefined program or variable*")]
    Undefined,
    /// The location cannot be reached (out of reach or past a joint limit).
    #[error("*Location out of range*")]
    OutOfRange,
    /// The first word is not a monitor command.
    #[error("*Unknown command*")]
    UnknownCommand,
    /// A command or instruction has a missing or malformed argument.
    #[error("*Invalid argument*")]
    InvalidArgument,
    /// The running program or motion was stopped by ABORT.
    #[error("*Aborted*")]
    Aborted,
    /// The real-time path mode stopped: 10 cycles without a good correction.
    #[error("*ALTER timeout*")]
    AlterTimeout,
    /// A command other than ABORT arrived while a program or motion runs.
    #[error("*Program running*")]
    Busy,
    /// Any other error line (its text between the asterisks).
    #[error("*{0}*")]
    Other(String),
}

impl ControllerError {
    /// The error an error line stands for, if `line` is one (`*…*`).
    pub fn from_line(line: &str) -> Option<Self> {
        let inner = line.trim().strip_prefix('*')?.strip_suffix('*')?;
        Some(match inner {
            "Undefined program or variable" => Self::Undefined,
            "Location out of range" => Self::OutOfRange,
            "Unknown command" => Self::UnknownCommand,
            "Invalid argument" => Self::InvalidArgument,
            "Aborted" => Self::Aborted,
            "ALTER timeout" => Self::AlterTimeout,
            "Program running" => Self::Busy,
            other => Self::Other(other.to_string()),
        })
    }
}

/// A Cartesian location: flange position (mm, base frame) and VAL O, A, T (deg).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Location {
    /// X, Y, Z, mm.
    pub pos_mm: [f64; 3],
    /// O, A, T, deg (see [`puma560::oat_to_rotation`]).
    pub oat_deg: [f64; 3],
}

impl Location {
    /// The location as a pose (m).
    pub fn to_pose(&self) -> Isometry3<f64> {
        puma560::pose_from(
            self.pos_mm.map(|v| v / 1000.0),
            self.oat_deg.map(f64::to_radians),
        )
    }

    /// The location of a pose.
    pub fn from_pose(pose: &Isometry3<f64>) -> Self {
        let t = pose.translation.vector;
        Self {
            pos_mm: [t.x * 1000.0, t.y * 1000.0, t.z * 1000.0],
            oat_deg: puma560::rotation_to_oat(&pose.rotation).map(f64::to_degrees),
        }
    }

    /// The six values X Y Z O A T.
    pub fn values(&self) -> [f64; 6] {
        let [x, y, z] = self.pos_mm;
        let [o, a, t] = self.oat_deg;
        [x, y, z, o, a, t]
    }

    /// From the six values X Y Z O A T.
    pub fn from_values(v: [f64; 6]) -> Self {
        Self {
            pos_mm: [v[0], v[1], v[2]],
            oat_deg: [v[3], v[4], v[5]],
        }
    }
}

/// Six numbers right-aligned in 10-character columns with 3 decimals.
pub fn format_row(v: &[f64; 6]) -> String {
    v.iter().map(|x| format!("{x:10.3}")).collect()
}

/// The header line of `WHERE`.
pub const WHERE_HEADER: &str = "         X         Y         Z         O         A         T";

/// The output lines of `WHERE`: header, location, joint angles (deg).
pub fn format_where(loc: &Location, joints_deg: &[f64; 6]) -> [String; 3] {
    [
        WHERE_HEADER.to_string(),
        format_row(&loc.values()),
        format_row(joints_deg),
    ]
}

/// What `WHERE` reported.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WhereReply {
    /// The flange location.
    pub location: Location,
    /// Joint angles, deg.
    pub joints_deg: [f64; 6],
}

/// Why output could not be parsed.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("cannot parse the {what} output: {why} (got {got:?})")]
pub struct ParseError {
    /// Which command's output.
    pub what: &'static str,
    /// What was wrong.
    pub why: &'static str,
    /// The offending text.
    pub got: String,
}

fn six(line: &str) -> Option<[f64; 6]> {
    let mut v = [0.0; 6];
    let mut it = line.split_whitespace();
    for x in &mut v {
        *x = it.next()?.parse().ok().filter(|f: &f64| f.is_finite())?;
    }
    it.next().is_none().then_some(v)
}

/// Parses the output lines of `WHERE`.
pub fn parse_where(lines: &[String]) -> Result<WhereReply, ParseError> {
    let err = |why| ParseError {
        what: "WHERE",
        why,
        got: lines.join(" | "),
    };
    let header = lines
        .iter()
        .position(|l| l.split_whitespace().eq(["X", "Y", "Z", "O", "A", "T"]))
        .ok_or_else(|| err("no `X Y Z O A T` header line"))?;
    let loc = lines
        .get(header + 1)
        .and_then(|l| six(l))
        .ok_or_else(|| err("the line after the header is not six numbers"))?;
    let joints = lines
        .get(header + 2)
        .and_then(|l| six(l))
        .ok_or_else(|| err("the joint line is not six numbers"))?;
    Ok(WhereReply {
        location: Location::from_values(loc),
        joints_deg: joints,
    })
}

/// What `STATUS` reported.
#[derive(Debug, Clone, PartialEq)]
pub struct StatusReply {
    /// The last program executed, if any.
    pub program: Option<String>,
    /// How it stands: `running`, `completed`, `aborted`, `failed` or `none`.
    pub program_state: String,
    /// Monitor speed, percent.
    pub speed_percent: f64,
    /// Whether the arm is moving.
    pub moving: bool,
    /// The arm configuration (`RIGHTY ABOVE FLIP`).
    pub config: String,
}

/// The output lines of `STATUS`.
pub fn format_status(s: &StatusReply) -> Vec<String> {
    vec![
        format!(
            "Program: {} {}",
            s.program.as_deref().unwrap_or("-"),
            s.program_state
        ),
        format!("Speed: {:.1}", s.speed_percent),
        format!("Arm: {}", if s.moving { "moving" } else { "stopped" }),
        format!("Config: {}", s.config),
    ]
}

/// Parses the output lines of `STATUS`.
pub fn parse_status(lines: &[String]) -> Result<StatusReply, ParseError> {
    let err = |why| ParseError {
        what: "STATUS",
        why,
        got: lines.join(" | "),
    };
    let field = |key: &str| {
        lines
            .iter()
            .find_map(|l| l.trim().strip_prefix(key).map(str::trim))
    };
    let mut prog = field("Program:")
        .ok_or_else(|| err("no `Program:` line"))?
        .split_whitespace();
    let name = prog.next().ok_or_else(|| err("empty `Program:` line"))?;
    let state = prog.next().unwrap_or("none").to_string();
    let speed = field("Speed:")
        .and_then(|s| s.parse().ok())
        .ok_or_else(|| err("no numeric `Speed:` line"))?;
    let moving = match field("Arm:") {
        Some("moving") => true,
        Some("stopped") => false,
        _ => return Err(err("no `Arm: moving|stopped` line")),
    };
    Ok(StatusReply {
        program: (name != "-").then(|| name.to_string()),
        program_state: state,
        speed_percent: speed,
        moving,
        config: field("Config:").unwrap_or("").to_string(),
    })
}

/// The checksum of the path-mode packets: the sum modulo 256 of the bytes.
pub fn checksum(bytes: &[u8]) -> u8 {
    bytes.iter().fold(0u8, |s, b| s.wrapping_add(*b))
}

/// Why a path-mode packet was rejected.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum PacketError {
    /// The first byte is not the expected header.
    #[error("bad header byte {0:#04x}")]
    Header(u8),
    /// The checksum does not match.
    #[error("bad checksum: {found:#04x}, expected {expected:#04x}")]
    Checksum {
        /// The checksum byte received.
        found: u8,
        /// The sum of the bytes before it.
        expected: u8,
    },
}

fn encode(header: u8, seq: u8, v: &[i16; 6]) -> [u8; PACKET_LEN] {
    let mut b = [0u8; PACKET_LEN];
    b[0] = header;
    b[1] = seq;
    for (i, x) in v.iter().enumerate() {
        b[2 + 2 * i..4 + 2 * i].copy_from_slice(&x.to_le_bytes());
    }
    b[14] = checksum(&b[..14]);
    b
}

fn decode(header: u8, b: &[u8; PACKET_LEN]) -> Result<(u8, [i16; 6]), PacketError> {
    if b[0] != header {
        return Err(PacketError::Header(b[0]));
    }
    let expected = checksum(&b[..14]);
    if b[14] != expected {
        return Err(PacketError::Checksum {
            found: b[14],
            expected,
        });
    }
    let mut v = [0i16; 6];
    for (i, x) in v.iter_mut().enumerate() {
        *x = i16::from_le_bytes([b[2 + 2 * i], b[3 + 2 * i]]);
    }
    Ok((b[1], v))
}

fn quantize(x: f64, unit: f64) -> i16 {
    (x / unit)
        .round()
        .clamp(f64::from(i16::MIN), f64::from(i16::MAX)) as i16
}

/// Controller → host, every 28 ms in path mode: the current flange pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StatusPacket {
    /// Sequence number (wraps).
    pub seq: u8,
    /// x, y, z in 0.1 mm; O, A, T in 0.01°.
    pub pose: [i16; 6],
}

impl StatusPacket {
    /// The packet for a location.
    pub fn new(seq: u8, loc: &Location) -> Self {
        let v = loc.values();
        let mut pose = [0i16; 6];
        for i in 0..6 {
            pose[i] = quantize(v[i], if i < 3 { 0.1 } else { 0.01 });
        }
        Self { seq, pose }
    }

    /// The pose as a location (mm, deg).
    pub fn location(&self) -> Location {
        let mut v = [0.0; 6];
        for (i, (x, p)) in v.iter_mut().zip(self.pose).enumerate() {
            *x = f64::from(p) * if i < 3 { 0.1 } else { 0.01 };
        }
        Location::from_values(v)
    }

    /// The bytes on the wire.
    pub fn encode(&self) -> [u8; PACKET_LEN] {
        encode(STATUS_HEADER, self.seq, &self.pose)
    }

    /// Decodes and checks a packet.
    pub fn decode(b: &[u8; PACKET_LEN]) -> Result<Self, PacketError> {
        decode(STATUS_HEADER, b).map(|(seq, pose)| Self { seq, pose })
    }
}

/// Host → controller, once per status packet: the pose increment for the next cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Correction {
    /// The status packet's sequence number, echoed.
    pub seq: u8,
    /// x, y, z in 0.01 mm; O, A, T in 0.001°.
    pub increment: [i16; 6],
}

impl Correction {
    /// A correction of `mm_deg` (x, y, z in mm; O, A, T in deg), saturated at
    /// the packet's range (±327 mm, ±32.7° per cycle).
    pub fn new(seq: u8, mm_deg: [f64; 6]) -> Self {
        let mut increment = [0i16; 6];
        for i in 0..6 {
            increment[i] = quantize(mm_deg[i], if i < 3 { 0.01 } else { 0.001 });
        }
        Self { seq, increment }
    }

    /// The increment in mm (x, y, z) and deg (O, A, T).
    pub fn mm_deg(&self) -> [f64; 6] {
        let mut v = [0.0; 6];
        for (i, (x, p)) in v.iter_mut().zip(self.increment).enumerate() {
            *x = f64::from(p) * if i < 3 { 0.01 } else { 0.001 };
        }
        v
    }

    /// The bytes on the wire.
    pub fn encode(&self) -> [u8; PACKET_LEN] {
        encode(CORRECTION_HEADER, self.seq, &self.increment)
    }

    /// Decodes and checks a packet.
    pub fn decode(b: &[u8; PACKET_LEN]) -> Result<Self, PacketError> {
        decode(CORRECTION_HEADER, b).map(|(seq, increment)| Self { seq, increment })
    }
}

/// Time one byte takes on the line at `baud` with 8N1 framing (10 bits).
pub fn byte_time(baud: u32) -> std::time::Duration {
    std::time::Duration::from_nanos(10_000_000_000 / u64::from(baud.max(1)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn packets_round_trip_and_reject_corruption() {
        let c = Correction::new(7, [-0.28, 0.0, 1.5, 0.0, -0.01, 0.002]);
        let mut b = c.encode();
        assert_eq!(Correction::decode(&b), Ok(c));
        assert_eq!(c.mm_deg()[0], -0.28);
        b[5] ^= 0x10;
        assert!(matches!(
            Correction::decode(&b),
            Err(PacketError::Checksum { .. })
        ));
        let s = StatusPacket::new(
            255,
            &Location::from_values([500.0, -150.0, 900.0, 10.0, 180.0, -90.0]),
        );
        assert_eq!(StatusPacket::decode(&s.encode()), Ok(s));
        assert_eq!(s.location().pos_mm, [500.0, -150.0, 900.0]);
        assert_eq!(
            StatusPacket::decode(&c.encode()),
            Err(PacketError::Header(CORRECTION_HEADER))
        );
        // The checksum is the plain byte sum.
        assert_eq!(checksum(&[0xff, 0x02, 0x01]), 0x02);
    }

    #[test]
    fn where_and_status_round_trip() {
        let loc = Location::from_values([500.0, -150.05, 812.5, 0.0, 180.0, 45.0]);
        let lines: Vec<String> = format_where(&loc, &[1.0, 2.0, 3.0, 4.0, 5.0, 6.0]).into();
        let w = parse_where(&lines).unwrap();
        assert_eq!(w.location, loc);
        assert_eq!(w.joints_deg, [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
        assert!(parse_where(&lines[..2]).is_err());
        let s = StatusReply {
            program: Some("get_top".into()),
            program_state: "completed".into(),
            speed_percent: 50.0,
            moving: false,
            config: "RIGHTY ABOVE FLIP".into(),
        };
        assert_eq!(parse_status(&format_status(&s)).unwrap(), s);
    }

    #[test]
    fn only_printable_ascii_passes_as_a_monitor_line() {
        assert_eq!(check_line_text("line", "SPEED 30"), Ok(()));
        assert_eq!(check_line_text("line", "~ !"), Ok(()));
        for bad in [
            "WHERE\r\nEX move_to_object",
            "WHERE\n",
            "a\x02b",
            "x\x7f",
            "é",
        ] {
            let e = check_line_text("line", bad).unwrap_err();
            assert!(e.contains("not printable ASCII"), "{bad:?}: {e}");
        }
    }

    #[test]
    fn error_lines_map_to_typed_errors_and_back() {
        for e in [
            ControllerError::Undefined,
            ControllerError::OutOfRange,
            ControllerError::UnknownCommand,
            ControllerError::InvalidArgument,
            ControllerError::Aborted,
            ControllerError::AlterTimeout,
            ControllerError::Busy,
            ControllerError::Other("Joint 5 limit stop".into()),
        ] {
            assert_eq!(ControllerError::from_line(&e.to_string()), Some(e));
        }
        assert_eq!(ControllerError::from_line("PROGRAM COMPLETED"), None);
    }
}
