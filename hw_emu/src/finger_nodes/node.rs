//! One emulated joint controller on the hand bus, exactly as docs/protocols.md §1
//! describes the real one: it latches its sensors and answers each SYNC with
//! JOINT_STATE, FLEXOR_FORCE and EXTENSOR_FORCE, applies the newest
//! POSITION_CMD on SYNC, follows CONTROL mode changes, holds its measured
//! position with fault bit 0 when servoing without a command for 50 ms, and
//! sends STATUS at 10 Hz and on every change. Time is passed in (`now_ns`),
//! so the watchdog is tested without sleeping.

use hand_ctl::protocol::{Message, NodeMode, fault_bit, node_state};

use super::joint::{Drive, JointParams, Joints};
use shm_layout::JOINTS_PER_FINGER;

/// The command watchdog (docs/protocols.md §1).
pub const WATCHDOG_NS: u64 = 50_000_000;
/// STATUS period.
pub const STATUS_PERIOD_NS: u64 = 100_000_000;

/// One finger node.
#[derive(Debug, Clone)]
pub struct Node {
    /// Finger index 0..4.
    pub finger: u8,
    /// Parameters of its joints.
    pub params: JointParams,
    /// Joint state.
    pub joints: Joints,
    /// Mode the host asked for.
    pub mode: NodeMode,
    /// Target applied at the last SYNC (rad).
    pub target: [f64; JOINTS_PER_FINGER],
    /// Newest POSITION_CMD not yet applied.
    pending: Option<[f64; JOINTS_PER_FINGER]>,
    /// Where the node holds in hold mode, on a watchdog trip or a fault.
    pub hold_at: [f64; JOINTS_PER_FINGER],
    /// Time of the newest POSITION_CMD (or of entering servo mode), ns.
    pub last_cmd_ns: u64,
    /// Set while the watchdog holds the finger; the time it tripped, ns.
    pub tripped_ns: Option<u64>,
    /// Latched fault bits (cleared by CONTROL with the clear flag).
    pub latched: u8,
    /// Fault bits injected by the emulator's controls (a faulty node).
    pub injected: u8,
    status_counter: u8,
    last_status_ns: Option<u64>,
    last_reported: (u8, u8),
}

impl Node {
    /// A node at rest at `q`, relaxed.
    pub fn new(finger: u8, params: JointParams, q: [f64; JOINTS_PER_FINGER]) -> Self {
        Self {
            finger,
            params,
            joints: Joints::at(q, &params),
            mode: NodeMode::Relaxed,
            target: q,
            pending: None,
            hold_at: q,
            last_cmd_ns: 0,
            tripped_ns: None,
            latched: 0,
            injected: 0,
            status_counter: 0,
            last_status_ns: None,
            last_reported: (0xFF, 0xFF),
        }
    }

    /// The STATUS state byte.
    pub fn state(&self) -> u8 {
        if self.injected != 0 {
            return node_state::FAULT;
        }
        match self.mode {
            NodeMode::Relaxed => node_state::RELAXED,
            NodeMode::Hold => node_state::HOLD,
            NodeMode::Servo if self.tripped_ns.is_some() => node_state::HOLD,
            NodeMode::Servo => node_state::SERVO,
        }
    }

    /// The STATUS fault bits.
    pub fn fault_bits(&self) -> u8 {
        self.latched | self.injected
    }

    /// What the servo drives toward now.
    pub fn drive(&self) -> Drive {
        if self.injected != 0 {
            return Drive::To(self.hold_at);
        }
        match self.mode {
            NodeMode::Relaxed => Drive::Relaxed,
            NodeMode::Hold => Drive::To(self.hold_at),
            NodeMode::Servo if self.tripped_ns.is_some() => Drive::To(self.hold_at),
            NodeMode::Servo => Drive::To(self.target),
        }
    }

    /// Handles a frame addressed to this node (commands and CONTROL).
    pub fn on_message(&mut self, msg: &Message, now_ns: u64) {
        match *msg {
            Message::PositionCmd { target_rad, .. } => {
                let mut t = target_rad;
                for (j, x) in t.iter_mut().enumerate() {
                    let c = x.clamp(self.params.lower_rad[j], self.params.upper_rad[j]);
                    if (c - *x).abs() > 1e-3 {
                        self.latched |= fault_bit::JOINT_LIMIT;
                    }
                    *x = c;
                }
                self.pending = Some(t);
                self.last_cmd_ns = now_ns;
                // A fresh command is not a stale one: servoing resumes (bit 0 stays latched).
                self.tripped_ns = None;
            }
            Message::Control {
                mode, clear_faults, ..
            } => {
                if clear_faults {
                    self.latched = 0;
                }
                if mode != self.mode {
                    match mode {
                        NodeMode::Hold => self.hold_at = self.joints.q,
                        NodeMode::Servo => {
                            // Start from where the finger is, not from a stale target.
                            self.target = self.joints.q;
                            self.pending = None;
                            self.last_cmd_ns = now_ns;
                            self.tripped_ns = None;
                        }
                        NodeMode::Relaxed => {}
                    }
                    self.mode = mode;
                }
            }
            _ => {}
        }
    }

    /// The three state frames latched at a SYNC, then the newest command applied.
    pub fn on_sync(&mut self) -> [Message; 3] {
        let f = self.finger;
        let out = [
            Message::JointState {
                finger: f,
                angle_rad: self.joints.q,
            },
            Message::FlexorForce {
                finger: f,
                force_n: self.joints.flexor_n,
            },
            Message::ExtensorForce {
                finger: f,
                force_n: self.joints.extensor_n,
            },
        ];
        if let Some(t) = self.pending.take() {
            self.target = t;
        }
        out
    }

    /// Advances the joints by `dt` against contact torques `tau_c`.
    pub fn step(&mut self, tau_c: &[f64; JOINTS_PER_FINGER], dt: f64) {
        let drive = self.drive();
        self.joints.step(&self.params, drive, tau_c, dt);
        let over = self
            .joints
            .flexor_n
            .iter()
            .chain(self.joints.extensor_n.iter())
            .any(|t| *t > self.params.over_force_n);
        if over {
            self.latched |= fault_bit::OVER_FORCE;
        }
    }

    /// Moves joint `j` by `delta` rad from outside (a person pushing the finger).
    pub fn push(&mut self, j: usize, delta: f64) {
        if j < 4 {
            let q = &mut self.joints.q[j];
            *q = (*q + delta).clamp(self.params.lower_rad[j], self.params.upper_rad[j]);
        }
    }

    /// Blocks joint `j` where it is now (`on`) or frees it.
    pub fn block(&mut self, j: usize, on: bool) {
        if j < 4 {
            self.joints.blocked[j] = on.then_some(self.joints.q[j]);
        }
    }

    /// Sets or clears injected fault bits; a faulted node holds where it is.
    pub fn inject(&mut self, bits: u8) {
        if bits != 0 && self.injected == 0 {
            self.hold_at = self.joints.q;
        }
        self.injected = bits;
    }

    /// Runs the watchdog: a servoing node without a command for 50 ms holds
    /// its measured position and latches fault bit 0.
    pub fn watchdog(&mut self, now_ns: u64) {
        if self.mode == NodeMode::Servo
            && self.tripped_ns.is_none()
            && now_ns.saturating_sub(self.last_cmd_ns) > WATCHDOG_NS
        {
            self.tripped_ns = Some(now_ns);
            self.hold_at = self.joints.q;
            self.latched |= fault_bit::COMMAND_TIMEOUT;
        }
    }

    /// A STATUS message if one is due (10 Hz, or the state or faults changed).
    pub fn status_due(&mut self, now_ns: u64) -> Option<Message> {
        let now = (self.state(), self.fault_bits());
        let periodic = self
            .last_status_ns
            .is_none_or(|t| now_ns.saturating_sub(t) >= STATUS_PERIOD_NS);
        if !periodic && now == self.last_reported {
            return None;
        }
        self.last_status_ns = Some(now_ns);
        self.last_reported = now;
        self.status_counter = self.status_counter.wrapping_add(1);
        let load: f64 = self.joints.servo_nm.iter().map(|t| t.abs()).sum();
        Some(Message::Status {
            finger: self.finger,
            state: now.0,
            fault_bits: now.1,
            temperature_c: (30.0 + 10.0 * load).clamp(0.0, 255.0) as u8,
            counter: self.status_counter,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn servoing() -> Node {
        let mut n = Node::new(1, JointParams::nominal(), [0.0, 0.3, 0.3, 0.1]);
        n.on_message(
            &Message::Control {
                finger: 1,
                mode: NodeMode::Servo,
                clear_faults: true,
            },
            0,
        );
        n
    }

    #[test]
    fn newest_command_is_applied_on_sync() {
        let mut n = servoing();
        n.on_message(
            &Message::PositionCmd {
                finger: 1,
                target_rad: [0.0, 0.5, 0.5, 0.2],
            },
            1,
        );
        n.on_message(
            &Message::PositionCmd {
                finger: 1,
                target_rad: [0.0, 0.6, 0.5, 0.2],
            },
            2,
        );
        assert_eq!(n.target, [0.0, 0.3, 0.3, 0.1]);
        let frames = n.on_sync();
        assert!(matches!(frames[0], Message::JointState { finger: 1, .. }));
        assert_eq!(n.target, [0.0, 0.6, 0.5, 0.2]);
    }

    #[test]
    fn watchdog_holds_measured_position_after_50ms_and_sets_bit_0() {
        let mut n = servoing();
        n.on_message(
            &Message::PositionCmd {
                finger: 1,
                target_rad: [0.0, 1.2, 0.5, 0.2],
            },
            0,
        );
        n.on_sync();
        for _ in 0..5 {
            n.step(&[0.0; 4], 0.004);
        }
        n.watchdog(WATCHDOG_NS);
        assert_eq!(n.state(), node_state::SERVO);
        n.watchdog(WATCHDOG_NS + 1);
        assert_eq!(n.state(), node_state::HOLD);
        assert_eq!(n.fault_bits() & fault_bit::COMMAND_TIMEOUT, 1);
        let held = n.joints.q;
        assert_eq!(n.drive(), Drive::To(held));
        let s = n.status_due(WATCHDOG_NS + 1);
        assert!(matches!(
            s,
            Some(Message::Status {
                state: node_state::HOLD,
                fault_bits: 1,
                ..
            })
        ));
        // A fresh command resumes the servo; the bit stays until cleared.
        n.on_message(
            &Message::PositionCmd {
                finger: 1,
                target_rad: held,
            },
            WATCHDOG_NS + 2,
        );
        assert_eq!(n.state(), node_state::SERVO);
        assert_eq!(n.fault_bits(), fault_bit::COMMAND_TIMEOUT);
    }

    #[test]
    fn status_goes_out_at_10hz_and_on_change() {
        let mut n = servoing();
        assert!(n.status_due(0).is_some());
        assert!(n.status_due(50_000_000).is_none());
        assert!(n.status_due(100_000_000).is_some());
        n.inject(fault_bit::OVER_TEMPERATURE);
        assert!(matches!(
            n.status_due(110_000_000),
            Some(Message::Status {
                state: node_state::FAULT,
                fault_bits: 8,
                ..
            })
        ));
    }

    #[test]
    fn commands_outside_the_limits_are_clamped_and_flagged() {
        let mut n = servoing();
        n.on_message(
            &Message::PositionCmd {
                finger: 1,
                target_rad: [0.0, 3.0, 0.5, 0.2],
            },
            0,
        );
        n.on_sync();
        assert_eq!(n.target[1], n.params.upper_rad[1]);
        assert_ne!(n.fault_bits() & fault_bit::JOINT_LIMIT, 0);
    }
}
