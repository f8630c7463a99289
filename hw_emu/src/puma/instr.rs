//! The VAL-II program instructions the emulated controller runs, parsed from
//! one line of a program (or of a monitor `DO`): the motion instructions
//! `MOVE`, `MOVES`, `APPRO`, `APPROS`, `DEPART`, `DEPARTS`, `DRIVE`, and
//! `DELAY`, `SPEED`, `TYPE`, `SET … = SHIFT(… BY dx, dy, dz)`, `HERE`,
//! `CALL` and the configuration instructions (`LEFTY` … `NOFLIP`).
//!
//! Names of programs and locations are case-insensitive (kept lower case);
//! keywords are too.

use arm_bridge::protocol::ControllerError;

/// A configuration change (takes effect at the next motion).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ConfigChange {
    /// LEFTY / RIGHTY (true).
    Righty(bool),
    /// BELOW / ABOVE (true).
    Above(bool),
    /// FLIP / NOFLIP (true).
    Noflip(bool),
}

/// One program instruction.
#[derive(Debug, Clone, PartialEq)]
pub enum Instr {
    /// Joint-interpolated motion to a location.
    Move(String),
    /// Straight-line motion to a location.
    Moves(String),
    /// Joint-interpolated motion to `mm` back along the location's tool z.
    Appro(String, f64),
    /// Straight-line APPRO.
    Appros(String, f64),
    /// Joint-interpolated motion `mm` back along the current tool z.
    Depart(f64),
    /// Straight-line DEPART.
    Departs(f64),
    /// Joint `joint` (1..6) by `deg` at `speed` percent.
    Drive {
        /// 1..6.
        joint: usize,
        /// Relative angle, deg.
        deg: f64,
        /// Speed, percent.
        speed: f64,
    },
    /// Wait, s.
    Delay(f64),
    /// Program speed, percent.
    Speed(f64),
    /// Print a line.
    Type(String),
    /// `SET dst = SHIFT(src BY dx, dy, dz)` (mm), or `SET dst = src`.
    Set {
        /// The location written.
        dst: String,
        /// The location read.
        src: String,
        /// The shift, mm.
        shift: [f64; 3],
    },
    /// Store the current location.
    Here(String),
    /// Run another program, then go on.
    Call(String),
    /// Change the arm configuration.
    Config(ConfigChange),
}

impl Instr {
    /// Whether the instruction moves the arm.
    pub fn is_motion(&self) -> bool {
        matches!(
            self,
            Instr::Move(_)
                | Instr::Moves(_)
                | Instr::Appro(..)
                | Instr::Appros(..)
                | Instr::Depart(_)
                | Instr::Departs(_)
                | Instr::Drive { .. }
        )
    }
}

/// A program or location name: a letter, then letters, digits, `_` or `.`.
/// (The rule of the stored files, [`arm_bridge::val2_files::stored_name`].)
pub fn name(s: &str) -> Result<String, ControllerError> {
    arm_bridge::val2_files::stored_name(s).ok_or(ControllerError::InvalidArgument)
}

fn number(s: &str) -> Result<f64, ControllerError> {
    s.trim()
        .parse::<f64>()
        .ok()
        .filter(|v| v.is_finite())
        .ok_or(ControllerError::InvalidArgument)
}

fn args(rest: &str) -> Vec<&str> {
    if rest.trim().is_empty() {
        Vec::new()
    } else {
        rest.split(',').map(str::trim).collect()
    }
}

fn loc_and_distance(rest: &str) -> Result<(String, f64), ControllerError> {
    match args(rest).as_slice() {
        [l, d] => Ok((name(l)?, number(d)?)),
        _ => Err(ControllerError::InvalidArgument),
    }
}

fn one_number(rest: &str) -> Result<f64, ControllerError> {
    match args(rest).as_slice() {
        [d] => number(d),
        _ => Err(ControllerError::InvalidArgument),
    }
}

fn set(rest: &str) -> Result<Instr, ControllerError> {
    let (dst, rhs) = rest
        .split_once('=')
        .ok_or(ControllerError::InvalidArgument)?;
    let dst = name(dst)?;
    let rhs = rhs.trim();
    let upper = rhs.to_ascii_uppercase();
    if let Some(inner) = upper
        .strip_prefix("SHIFT")
        .map(str::trim_start)
        .and_then(|s| s.strip_prefix('('))
        .and_then(|s| s.strip_suffix(')'))
    {
        let (src, by) = inner
            .split_once(" BY ")
            .ok_or(ControllerError::InvalidArgument)?;
        let d = args(by);
        let [dx, dy, dz] = d.as_slice() else {
            return Err(ControllerError::InvalidArgument);
        };
        Ok(Instr::Set {
            dst,
            src: name(src)?,
            shift: [number(dx)?, number(dy)?, number(dz)?],
        })
    } else {
        Ok(Instr::Set {
            dst,
            src: name(rhs)?,
            shift: [0.0; 3],
        })
    }
}

/// Parses one instruction. An unknown keyword is
/// [`ControllerError::UnknownCommand`]; bad arguments are
/// [`ControllerError::InvalidArgument`].
pub fn parse(line: &str) -> Result<Instr, ControllerError> {
    let line = line.trim();
    let (word, rest) = line
        .split_once(char::is_whitespace)
        .map_or((line, ""), |(w, r)| (w, r.trim()));
    let none = |i: Instr| {
        if rest.is_empty() {
            Ok(i)
        } else {
            Err(ControllerError::InvalidArgument)
        }
    };
    match word.to_ascii_uppercase().as_str() {
        "MOVE" => Ok(Instr::Move(name(rest)?)),
        "MOVES" => Ok(Instr::Moves(name(rest)?)),
        "APPRO" => loc_and_distance(rest).map(|(l, d)| Instr::Appro(l, d)),
        "APPROS" => loc_and_distance(rest).map(|(l, d)| Instr::Appros(l, d)),
        "DEPART" => one_number(rest).map(Instr::Depart),
        "DEPARTS" => one_number(rest).map(Instr::Departs),
        "DRIVE" => match args(rest).as_slice() {
            [j, d, s] => {
                let joint = number(j)?;
                let speed = number(s)?;
                if joint.fract() != 0.0 || !(1.0..=6.0).contains(&joint) || speed <= 0.0 {
                    return Err(ControllerError::InvalidArgument);
                }
                Ok(Instr::Drive {
                    joint: joint as usize,
                    deg: number(d)?,
                    speed: speed.min(100.0),
                })
            }
            _ => Err(ControllerError::InvalidArgument),
        },
        "DELAY" => one_number(rest)
            .and_then(|s| {
                if s >= 0.0 {
                    Ok(s)
                } else {
                    Err(ControllerError::InvalidArgument)
                }
            })
            .map(Instr::Delay),
        "SPEED" => {
            // `SPEED n` or `SPEED n ALWAYS`.
            let n = rest.split_whitespace().next().unwrap_or("");
            let v = number(n)?;
            if v <= 0.0 || v > 100.0 {
                return Err(ControllerError::InvalidArgument);
            }
            Ok(Instr::Speed(v))
        }
        "TYPE" => {
            let text = rest
                .strip_prefix('"')
                .and_then(|s| s.strip_suffix('"'))
                .ok_or(ControllerError::InvalidArgument)?;
            Ok(Instr::Type(text.to_string()))
        }
        "SET" => set(rest),
        "HERE" => Ok(Instr::Here(name(rest)?)),
        "CALL" => Ok(Instr::Call(name(rest.trim_end_matches("()"))?)),
        "LEFTY" => none(Instr::Config(ConfigChange::Righty(false))),
        "RIGHTY" => none(Instr::Config(ConfigChange::Righty(true))),
        "ABOVE" => none(Instr::Config(ConfigChange::Above(true))),
        "BELOW" => none(Instr::Config(ConfigChange::Above(false))),
        "FLIP" => none(Instr::Config(ConfigChange::Noflip(false))),
        "NOFLIP" => none(Instr::Config(ConfigChange::Noflip(true))),
        _ => Err(ControllerError::UnknownCommand),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_the_instruction_subset() {
        assert_eq!(
            parse("MOVE Final_Arm_Pos"),
            Ok(Instr::Move("final_arm_pos".into()))
        );
        assert_eq!(
            parse("appro pick, 50"),
            Ok(Instr::Appro("pick".into(), 50.0))
        );
        assert_eq!(parse("DEPARTS 80.5"), Ok(Instr::Departs(80.5)));
        assert_eq!(
            parse("DRIVE 6, -45, 30"),
            Ok(Instr::Drive {
                joint: 6,
                deg: -45.0,
                speed: 30.0
            })
        );
        assert_eq!(
            parse("SET up = SHIFT(pick BY 0, 0, 120)"),
            Ok(Instr::Set {
                dst: "up".into(),
                src: "pick".into(),
                shift: [0.0, 0.0, 120.0]
            })
        );
        assert_eq!(
            parse("TYPE \"hello, world\""),
            Ok(Instr::Type("hello, world".into()))
        );
        assert_eq!(
            parse("FLIP"),
            Ok(Instr::Config(ConfigChange::Noflip(false)))
        );
        assert_eq!(parse("SPEED 30 ALWAYS"), Ok(Instr::Speed(30.0)));
    }

    #[test]
    fn rejects_bad_lines_with_the_right_error() {
        assert_eq!(parse("FLY home"), Err(ControllerError::UnknownCommand));
        assert_eq!(parse("MOVE"), Err(ControllerError::InvalidArgument));
        assert_eq!(parse("APPRO pick"), Err(ControllerError::InvalidArgument));
        assert_eq!(
            parse("DRIVE 7, 10, 50"),
            Err(ControllerError::InvalidArgument)
        );
        assert_eq!(parse("SPEED 0"), Err(ControllerError::InvalidArgument));
        assert_eq!(parse("DELAY -1"), Err(ControllerError::InvalidArgument));
        assert_eq!(parse("MOVE 9lives"), Err(ControllerError::InvalidArgument));
    }
}
