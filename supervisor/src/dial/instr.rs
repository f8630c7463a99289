//! The default instruction set (§7): the table of signatures, what each
//! instruction drives and how long it lasts, and the load-time check that
//! turns a definition's arguments into a resolved [`Instr`].
//!
//! Resources are a bit set: bit 4F+J is joint J of finger F (the mask
//! layout of §7), bit 16 is the arm. "Finger F" is its nibble, "the hand"
//! all 16 joint bits, so `limp 0x0006` and `move_finger 0 …` conflict while
//! `limp 0x0060` and `move_finger 0 …` do not.
//!
//! Checking a definition against this table is [`super::resolve`].

use shm_layout::{FINGERS, JointMask};

/// Resources an occurrence drives (see the module doc).
pub type Resources = u32;
/// All joints of the hand.
pub const HAND: Resources = JointMask::ALL.bits() as Resources;
/// The arm.
pub const ARM: Resources = 1 << 16;

/// The joints of finger `f`.
pub fn finger(f: u8) -> Resources {
    Resources::from(JointMask::whole_finger(usize::from(f)).bits())
}

/// Human-readable name of a resource set ("finger 1", "hand", "arm", …).
pub fn describe(r: Resources) -> String {
    match r {
        0 => "-".into(),
        HAND => "hand".into(),
        ARM => "arm".into(),
        _ if r & ARM == 0 && (0..FINGERS as u8).any(|f| r == finger(f)) => {
            format!(
                "finger {}",
                (0..FINGERS as u8).find(|&f| r == finger(f)).unwrap_or(0)
            )
        }
        _ => format!("joints 0x{:04x}", r & HAND),
    }
}

/// How long an occurrence lasts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Length {
    /// Its ticks: a motion the engine plans in logical time, or nothing.
    Ticks,
    /// Its ticks or less: a guarded move.
    TicksOrLess,
    /// Its ticks, stretched if the device is slower (arm commands).
    Device,
    /// Until it completes: its last tick is stretched as needed.
    Indeterminate,
}

/// The contact a guarded move stops on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Contact {
    /// TACTILE CONTACT.
    Tactile,
    /// FORCE CONTACT.
    Force,
    /// POSITION CONTACT.
    Position,
}

/// A checked instruction with its arguments in script units.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
#[serde(rename_all = "snake_case", tag = "op")]
pub enum Instr {
    /// TRAJECTORY MOVE (`goto: false`) or GOTO MOVE of finger `finger`'s joints, centidegrees.
    Finger {
        finger: u8,
        joints_cdeg: [f64; 4],
        goto: bool,
    },
    /// TRAJECTORY MOVE of a fingertip, palm frame, mm.
    Tip { finger: u8, tip_mm: [f64; 3] },
    /// GUARDED MOVE to the joints, centidegrees.
    Guarded {
        contact: Contact,
        finger: u8,
        joints_cdeg: [f64; 4],
    },
    /// TRAJECTORY MOVE of the hand to a named pose.
    HandPose { pose: String },
    /// GRASP WITH FORCE; threshold in newtons (`grasp_force` gives cN, `get_force` N).
    Grasp {
        joint_mask: u16,
        tendon_mask: u16,
        threshold_n: f64,
    },
    /// LIMP of the joints in the mask.
    Limp { joint_mask: u16 },
    /// Store the measured joints as a pose of this run.
    SavePose { pose: String },
    /// One VAL-II monitor command.
    PumaCommand { text: String },
    /// MOVE to a stored location.
    MoveArm { location: String },
    /// Down along tool −Z until a tendon differential in the mask exceeds the threshold (N).
    PumaMutForce { tendon_mask: u16, threshold_n: f64 },
    /// Down along tool −Z until a pad has `area_taxels` taxels in contact.
    PumaMutTact { area_taxels: u16 },
    /// Nothing.
    Wait,
}

/// The type of a parameter.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum Ty {
    Finger,
    Number,
    Mask,
    Threshold,
    Area,
    Pose,
    Location,
    Command,
}

impl Ty {
    pub(super) fn describe(self) -> &'static str {
        match self {
            Ty::Finger => "a finger number 0..3",
            Ty::Number => "a number",
            Ty::Mask => "a 16-bit mask (integer, e.g. 0x0666)",
            Ty::Threshold => "a number >= 0",
            Ty::Area => "an integer 1..256 (taxels)",
            Ty::Pose => "a pose name in quotes",
            Ty::Location => "a location name in quotes",
            Ty::Command => "a VAL-II command in quotes",
        }
    }
}

/// One row of the instruction table.
#[derive(Debug)]
pub struct Spec {
    /// The instruction's name.
    pub name: &'static str,
    pub(super) params: &'static [(&'static str, Ty)],
    /// Parameters from this index on are optional, all together.
    pub(super) required: usize,
    /// How long an occurrence lasts.
    pub length: Length,
}

impl Spec {
    /// The signature as a user writes it, e.g. `move_finger F j0 j1 j2 j3`.
    pub fn signature(&self) -> String {
        let mut s = self.name.to_string();
        for (i, (p, _)) in self.params.iter().enumerate() {
            if i == self.required {
                s.push_str(" [");
            } else {
                s.push(' ');
            }
            s.push_str(p);
        }
        if self.required < self.params.len() {
            s.push(']');
        }
        s
    }
}

const FINGER_JOINTS: &[(&str, Ty)] = &[
    ("F", Ty::Finger),
    ("j0", Ty::Number),
    ("j1", Ty::Number),
    ("j2", Ty::Number),
    ("j3", Ty::Number),
];
const GRASP: &[(&str, Ty)] = &[
    ("JMASK", Ty::Mask),
    ("TMASK", Ty::Mask),
    ("THRESHOLD", Ty::Threshold),
];

const fn spec(name: &'static str, params: &'static [(&'static str, Ty)], length: Length) -> Spec {
    Spec {
        name,
        params,
        required: params.len(),
        length,
    }
}

/// The default instruction set of §7.
pub static TABLE: &[Spec] = &[
    spec("move_finger", FINGER_JOINTS, Length::Ticks),
    spec("goto_finger", FINGER_JOINTS, Length::Ticks),
    spec(
        "move_tip",
        &[
            ("F", Ty::Finger),
            ("x", Ty::Number),
            ("y", Ty::Number),
            ("z", Ty::Number),
        ],
        Length::Ticks,
    ),
    spec("guarded_tact", FINGER_JOINTS, Length::TicksOrLess),
    spec("guarded_force", FINGER_JOINTS, Length::TicksOrLess),
    spec("guarded_pos", FINGER_JOINTS, Length::TicksOrLess),
    spec("hand_pose", &[("\"name\"", Ty::Pose)], Length::Ticks),
    spec("grasp_force", GRASP, Length::Indeterminate),
    spec("get_force", GRASP, Length::Indeterminate),
    spec("limp", &[("JMASK", Ty::Mask)], Length::Ticks),
    spec("save_pose", &[("\"name\"", Ty::Pose)], Length::Ticks),
    spec(
        "puma_command",
        &[("\"VAL-II command\"", Ty::Command)],
        Length::Device,
    ),
    spec(
        "move_arm",
        &[("\"location\"", Ty::Location)],
        Length::Device,
    ),
    Spec {
        name: "puma_mut_force",
        params: &[("TMASK", Ty::Mask), ("THRESHOLD", Ty::Threshold)],
        required: 0,
        length: Length::Indeterminate,
    },
    Spec {
        name: "puma_mut_tact",
        params: &[("AREA", Ty::Area)],
        required: 0,
        length: Length::Indeterminate,
    },
    spec("wait", &[], Length::Ticks),
];

/// The row for `name`.
pub fn lookup(name: &str) -> Option<&'static Spec> {
    TABLE.iter().find(|s| s.name == name)
}
