//! The instructions of §7 as requests on shared memory: a resolved
//! [`Instr`] with its ticks becomes a `hand/command` (hand_ctl) or an
//! `arm/command` (arm_bridge) request, or stays in the engine (`wait`,
//! `save_pose`). Units change here: centidegrees → rad, mm → m,
//! centinewtons were already made newtons by the checker. Pure functions,
//! so the mapping is tested without devices.

use std::collections::HashMap;
use std::time::Duration;

use shm_layout::arm::{ArmCommand, ArmCommandKind, TouchSense};
use shm_layout::hand::{ContactKind, FingerJoints, HandCommand, HandCommandKind};
use shm_layout::{FingerMask, FixedText};

use super::instr::{Contact, Instr};

/// What one occurrence asks of the devices.
#[derive(Debug, Clone, Copy)]
pub enum Wire {
    /// A hand_ctl request.
    Hand(HandCommand),
    /// An arm_bridge request.
    Arm(ArmCommand),
    /// Nothing to send: `wait`.
    Nothing,
    /// Store the measured joints under this name (`save_pose`); done by the engine.
    SavePose,
}

fn rad(cdeg: [f64; 4]) -> [f64; 4] {
    cdeg.map(|c| (c / 100.0).to_radians())
}

/// The request for `instr` lasting `duration` (its ticks × the period);
/// `saved` holds the poses `save_pose` stored in this run. Err: a name too
/// long for the wire.
pub fn request(
    id: u64,
    instr: &Instr,
    duration: Duration,
    saved: &HashMap<String, FingerJoints>,
) -> Result<Wire, String> {
    let hand = |kind: HandCommandKind| HandCommand::new(id, kind);
    let secs = duration.as_secs_f64();
    let arm = |kind: ArmCommandKind, text: &str| -> Result<ArmCommand, String> {
        let t = FixedText::<92>::new(text);
        if t.truncated() {
            return Err(format!("{text:?} is longer than 92 bytes"));
        }
        let mut c = ArmCommand::new(id, kind);
        c.text = t;
        Ok(c)
    };
    Ok(match instr {
        Instr::Finger {
            finger,
            joints_cdeg,
            goto,
        } => {
            let kind = if *goto {
                HandCommandKind::Goto
            } else {
                HandCommandKind::TrajectoryJoint
            };
            let mut c = hand(kind);
            c.finger_mask = FingerMask::one(usize::from(*finger)).bits();
            c.target_rad[usize::from(*finger)] = rad(*joints_cdeg);
            c.duration_s = secs;
            Wire::Hand(c)
        }
        Instr::Tip { finger, tip_mm } => {
            let mut c = hand(HandCommandKind::TrajectoryTip);
            c.finger_mask = FingerMask::one(usize::from(*finger)).bits();
            c.tip_m[usize::from(*finger)] = tip_mm.map(|v| v / 1000.0);
            c.duration_s = secs;
            Wire::Hand(c)
        }
        Instr::Guarded {
            contact,
            finger,
            joints_cdeg,
        } => {
            let mut c = hand(HandCommandKind::Guarded);
            c.contact = match contact {
                Contact::Tactile => ContactKind::Tactile,
                Contact::Force => ContactKind::Force,
                Contact::Position => ContactKind::Position,
            }
            .as_u8();
            c.finger_mask = FingerMask::one(usize::from(*finger)).bits();
            c.target_rad[usize::from(*finger)] = rad(*joints_cdeg);
            c.duration_s = secs;
            Wire::Hand(c)
        }
        Instr::HandPose { pose } => match saved.get(pose) {
            Some(q) => {
                let mut c = hand(HandCommandKind::TrajectoryJoint);
                c.finger_mask = FingerMask::ALL.bits();
                c.target_rad = *q;
                c.duration_s = secs;
                Wire::Hand(c)
            }
            None => {
                let mut c = hand(HandCommandKind::TrajectoryPose);
                c.pose.set(pose);
                if c.pose.truncated() {
                    return Err(format!("pose name {pose:?} is longer than 28 bytes"));
                }
                c.duration_s = secs;
                Wire::Hand(c)
            }
        },
        Instr::Grasp {
            joint_mask,
            tendon_mask,
            threshold_n,
        } => {
            let mut c = hand(HandCommandKind::Grasp);
            c.joint_mask = *joint_mask;
            c.tendon_mask = *tendon_mask;
            c.force_threshold_n = *threshold_n;
            Wire::Hand(c)
        }
        Instr::Limp { joint_mask } => {
            let mut c = hand(HandCommandKind::Limp);
            c.joint_mask = *joint_mask;
            c.duration_s = secs;
            Wire::Hand(c)
        }
        Instr::SavePose { .. } => Wire::SavePose,
        Instr::PumaCommand { text } => {
            let mut words = text.split_whitespace();
            let verb = words.next().unwrap_or("").to_ascii_uppercase();
            match (verb.as_str(), words.next(), words.next()) {
                ("EX" | "EXECUTE", Some(program), None) => {
                    Wire::Arm(arm(ArmCommandKind::Execute, program)?)
                }
                _ => Wire::Arm(arm(ArmCommandKind::Monitor, text)?),
            }
        }
        Instr::MoveArm { location } => Wire::Arm(arm(ArmCommandKind::MoveTo, location)?),
        Instr::PumaMutForce {
            tendon_mask,
            threshold_n,
        } => {
            let mut c = arm(ArmCommandKind::MoveUntilTouch, "")?;
            c.touch_sense = TouchSense::Force.as_u8();
            c.touch_tendon_mask = *tendon_mask;
            c.touch_threshold_n = *threshold_n;
            Wire::Arm(c)
        }
        Instr::PumaMutTact { area_taxels } => {
            let mut c = arm(ArmCommandKind::MoveUntilTouch, "")?;
            c.touch_sense = TouchSense::Tactile.as_u8();
            c.touch_area_taxels = *area_taxels;
            Wire::Arm(c)
        }
        Instr::Wait => Wire::Nothing,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn req(instr: Instr) -> Wire {
        request(7, &instr, Duration::from_millis(600), &HashMap::new()).unwrap()
    }

    #[test]
    fn finger_moves_become_joint_trajectories_in_rad_over_their_ticks() {
        let Wire::Hand(c) = req(Instr::Finger {
            finger: 1,
            joints_cdeg: [0.0, 9000.0, 4500.0, -1000.0],
            goto: false,
        }) else {
            panic!()
        };
        assert_eq!(c.kind, HandCommandKind::TrajectoryJoint.as_u8());
        assert_eq!((c.request_id, c.finger_mask), (7, 0b10));
        assert!((c.target_rad[1][1] - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        assert!((c.target_rad[1][3] + 10f64.to_radians()).abs() < 1e-12);
        assert!((c.duration_s - 0.6).abs() < 1e-12);
    }

    #[test]
    fn guarded_grasp_pose_and_limp() {
        let Wire::Hand(c) = req(Instr::Guarded {
            contact: Contact::Tactile,
            finger: 2,
            joints_cdeg: [0.0; 4],
        }) else {
            panic!()
        };
        assert_eq!(c.contact, ContactKind::Tactile.as_u8());
        assert_eq!(c.finger_mask, 0b100);
        let Wire::Hand(c) = req(Instr::Grasp {
            joint_mask: 0x0666,
            tendon_mask: 0x0222,
            threshold_n: 3.0,
        }) else {
            panic!()
        };
        assert_eq!(
            (c.joint_mask, c.tendon_mask, c.force_threshold_n),
            (0x0666, 0x0222, 3.0)
        );
        let Wire::Hand(c) = req(Instr::HandPose {
            pose: "open_hand".into(),
        }) else {
            panic!()
        };
        assert_eq!(c.kind, HandCommandKind::TrajectoryPose.as_u8());
        assert_eq!(c.pose.as_str(), "open_hand");
        let mut saved = HashMap::new();
        saved.insert("mine".to_string(), [[0.25; 4]; 4]);
        let w = request(
            1,
            &Instr::HandPose {
                pose: "mine".into(),
            },
            Duration::from_secs(1),
            &saved,
        );
        let Ok(Wire::Hand(c)) = w else { panic!() };
        assert_eq!(c.kind, HandCommandKind::TrajectoryJoint.as_u8());
        assert_eq!((c.finger_mask, c.target_rad[3][2]), (0xF, 0.25));
        let Wire::Hand(c) = req(Instr::Limp { joint_mask: 0x00F0 }) else {
            panic!()
        };
        assert_eq!((c.joint_mask, c.duration_s), (0x00F0, 0.6));
    }

    #[test]
    fn arm_instructions_become_execute_move_monitor_and_touch_requests() {
        let Wire::Arm(c) = req(Instr::PumaCommand {
            text: "ex relocate_object".into(),
        }) else {
            panic!()
        };
        assert_eq!(c.kind, ArmCommandKind::Execute.as_u8());
        assert_eq!(c.text.as_str(), "relocate_object");
        let Wire::Arm(c) = req(Instr::PumaCommand {
            text: "SPEED 30".into(),
        }) else {
            panic!()
        };
        assert_eq!(
            (c.kind, c.text.as_str()),
            (ArmCommandKind::Monitor.as_u8(), "SPEED 30")
        );
        let Wire::Arm(c) = req(Instr::MoveArm {
            location: "final_arm_pos".into(),
        }) else {
            panic!()
        };
        assert_eq!(c.kind, ArmCommandKind::MoveTo.as_u8());
        let Wire::Arm(c) = req(Instr::PumaMutForce {
            tendon_mask: 0x0666,
            threshold_n: 2.5,
        }) else {
            panic!()
        };
        assert_eq!(c.touch_sense, TouchSense::Force.as_u8());
        assert_eq!((c.touch_tendon_mask, c.touch_threshold_n), (0x0666, 2.5));
        let Wire::Arm(c) = req(Instr::PumaMutTact { area_taxels: 4 }) else {
            panic!()
        };
        assert_eq!(
            (c.touch_sense, c.touch_area_taxels),
            (TouchSense::Tactile.as_u8(), 4)
        );
        assert!(matches!(req(Instr::Wait), Wire::Nothing));
        let long = "x".repeat(100);
        let e = request(
            1,
            &Instr::MoveArm { location: long },
            Duration::ZERO,
            &HashMap::new(),
        );
        assert!(e.unwrap_err().contains("longer than 92 bytes"));
    }
}
