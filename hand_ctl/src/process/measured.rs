//! What the hard loop has measured of the finger nodes: the newest state
//! frames' values (the last value kept for a missing frame), which frames of
//! the current cycle have arrived ([`StateFrames`]), each node's STATUS and
//! the host's accounting of silent nodes — faulted after
//! [`MISSING_CYCLES_FAULT`] cycles without a frame, taken back after
//! [`RECOVERY_CYCLES`] complete ones.

use shm_layout::hand::{FingerJoints, NodeStatus};
use shm_layout::{FINGERS, FingerMask, JOINTS_PER_FINGER};

use super::{MISSING_CYCLES_FAULT, RECOVERY_CYCLES};
use crate::bus::CanFrame;
use crate::protocol::{self, Message, StateFrame, StateFrames, node_state};

/// What the loop has measured, the hard loop's own state.
#[derive(Debug, Clone, Copy)]
pub(super) struct Measured {
    pub joint: FingerJoints,
    pub flexor: FingerJoints,
    pub extensor: FingerJoints,
    /// The state frames of this cycle so far.
    pub got: StateFrames,
    pub node: [NodeStatus; FINGERS],
    /// Per node: consecutive complete cycles.
    pub streak: [u32; FINGERS],
    pub decode_errors: u64,
    /// Shared-memory publishes and receives that failed (counted into the
    /// heartbeat's faults, so `dexctl status` shows them).
    pub ipc_errors: u64,
}

impl Measured {
    pub fn new() -> Self {
        Self {
            joint: [[0.0; JOINTS_PER_FINGER]; FINGERS],
            flexor: [[0.0; JOINTS_PER_FINGER]; FINGERS],
            extensor: [[0.0; JOINTS_PER_FINGER]; FINGERS],
            got: StateFrames::none(),
            node: [NodeStatus::default(); FINGERS],
            streak: [0; FINGERS],
            decode_errors: 0,
            ipc_errors: 0,
        }
    }

    /// Takes one frame from the bus.
    pub fn take(&mut self, frame: &CanFrame) {
        match protocol::decode(frame) {
            Ok(Message::JointState { finger, angle_rad }) => {
                self.state_frame(finger, StateFrame::Joint, angle_rad);
            }
            Ok(Message::FlexorForce { finger, force_n }) => {
                self.state_frame(finger, StateFrame::Flexor, force_n);
            }
            Ok(Message::ExtensorForce { finger, force_n }) => {
                self.state_frame(finger, StateFrame::Extensor, force_n);
            }
            Ok(Message::Status {
                finger,
                state,
                fault_bits,
                temperature_c,
                ..
            }) => {
                if let Some(n) = self.node.get_mut(usize::from(finger)) {
                    n.state = state;
                    n.fault_bits = fault_bits;
                    n.temperature_c = temperature_c;
                }
            }
            // Frames of other nodes (our own echoes on a real bus): not ours to read.
            Ok(_) => {}
            Err(_) => self.decode_errors += 1,
        }
    }

    fn state_frame(&mut self, finger: u8, kind: StateFrame, values: [f64; JOINTS_PER_FINGER]) {
        let f = usize::from(finger);
        let slot = match kind {
            StateFrame::Joint => self.joint.get_mut(f),
            StateFrame::Flexor => self.flexor.get_mut(f),
            StateFrame::Extensor => self.extensor.get_mut(f),
        };
        if let Some(v) = slot {
            *v = values;
            self.got.arrived(f, kind);
        }
    }

    /// Whether every node but those faulted for silence has answered this
    /// cycle (a silent node is still waited for, asleep, until the deadline).
    pub fn complete_but_faulted(&self) -> bool {
        (0..FINGERS).all(|f| self.got.complete(f) || self.node[f].host_faulted != 0)
    }

    /// Accounts the cycle's frames per node.
    pub fn account(&mut self) {
        for f in 0..FINGERS {
            let n = &mut self.node[f];
            n.frames_missed += u64::from(self.got.missing(f));
            if self.got.silent(f) {
                n.missing_cycles += 1;
                self.streak[f] = 0;
                if n.missing_cycles >= MISSING_CYCLES_FAULT {
                    n.host_faulted = 1;
                }
            } else {
                n.missing_cycles = 0;
                self.streak[f] = if self.got.complete(f) {
                    self.streak[f] + 1
                } else {
                    0
                };
                if n.host_faulted != 0 && self.streak[f] >= RECOVERY_CYCLES {
                    n.host_faulted = 0;
                }
            }
        }
    }

    /// The nodes that answered this cycle with a JOINT_STATE.
    pub fn answered(&self) -> FingerMask {
        FingerMask::from_fn(|f| self.got.has(f, StateFrame::Joint))
    }

    /// Per node: faulted for the host (silent) or in fault state.
    pub fn faulted(&self) -> [bool; FINGERS] {
        core::array::from_fn(|f| {
            self.node[f].host_faulted != 0 || self.node[f].state == node_state::FAULT
        })
    }
}
