//! The empty value of each shared-memory type a process publishes or a test
//! fakes before it has anything to say: one `EMPTY` constant per type, so
//! nobody builds one field by field or with `mem::zeroed`. "Unknown"
//! quantities of the arm are NaN (a reader must not take them for a pose at
//! the origin); counts, flags and texts are zero or empty; the epoch is 0
//! (a publisher sets its own `start_epoch` before the first sample).

use crate::arm::{ArmOutcome, ArmOutcomes, ArmRequestOutcome, ArmState};
use crate::hand::{FingerFlags, HandOutcomes, HandState, LoopTiming, NodeStatus, RequestStatus};
use crate::tactile::{HoughLine, MAX_LINES, PAD_SIDE, PadFeatures, TactileScan};
use crate::{ARM_JOINTS, FINGERS, FixedText, JOINTS_PER_FINGER};

impl NodeStatus {
    /// A node not heard from.
    pub const EMPTY: Self = Self {
        state: 0,
        fault_bits: 0,
        temperature_c: 0,
        host_faulted: 0,
        missing_cycles: 0,
        frames_missed: 0,
    };
}

impl LoopTiming {
    /// No cycle measured yet.
    pub const EMPTY: Self = Self {
        rate_hz: 0.0,
        period_err_p50_us: 0.0,
        period_err_p99_us: 0.0,
        period_err_max_us: 0.0,
        exec_p99_us: 0.0,
        overruns: 0,
    };
}

impl FingerFlags {
    /// No rule acted.
    pub const EMPTY: Self = Self {
        beyond_limits: 0,
        clamped: 0,
        tendon_held: 0,
        held_for: 0,
        frozen: 0,
        _pad: [0; 3],
    };
}

impl RequestStatus {
    /// No request ([`RequestStatus::none`]).
    pub const EMPTY: Self = Self::none();
}

impl HandState {
    /// Before the first cycle: all angles, forces and positions 0, no request.
    pub const EMPTY: Self = Self {
        cycle: 0,
        time_ns: 0,
        epoch: 0,
        joint_rad: [[0.0; JOINTS_PER_FINGER]; FINGERS],
        desired_rad: [[0.0; JOINTS_PER_FINGER]; FINGERS],
        flexor_n: [[0.0; JOINTS_PER_FINGER]; FINGERS],
        extensor_n: [[0.0; JOINTS_PER_FINGER]; FINGERS],
        tip_m: [[0.0; 3]; FINGERS],
        node: [NodeStatus::EMPTY; FINGERS],
        active: RequestStatus::EMPTY,
        last_done: RequestStatus::EMPTY,
        recent: HandOutcomes::new(RequestStatus::EMPTY),
        timing: LoopTiming::EMPTY,
        estop: 0,
        _pad: [0; 7],
        fingers: [FingerFlags::EMPTY; FINGERS],
    };
}

impl ArmRequestOutcome {
    /// No request ([`ArmRequestOutcome::none`]).
    pub const EMPTY: Self = Self::none();
}

impl ArmState {
    /// Before the controller has answered: pose, joints, touch height and
    /// speed unknown (NaN), nothing moving, the link not up, no outcome.
    pub const EMPTY: Self = Self {
        time_ns: 0,
        epoch: 0,
        wrist_m: [f64::NAN; 3],
        wrist_oat_rad: [f64::NAN; 3],
        joint_rad: [f64::NAN; ARM_JOINTS],
        moving: 0,
        program_running: 0,
        link_ok: 0,
        alter_mode: 0,
        outcome: ArmOutcome::None.as_u8(),
        _pad: [0; 3],
        last_request_id: 0,
        touch_height_m: f64::NAN,
        speed_percent: f64::NAN,
        message: FixedText::empty(),
        program: FixedText::empty(),
        recent: ArmOutcomes::new(ArmRequestOutcome::EMPTY),
    };
}

impl HoughLine {
    /// No line.
    pub const EMPTY: Self = Self {
        rho_taxel: 0.0,
        theta_rad: 0.0,
        votes: 0,
    };
}

impl PadFeatures {
    /// A pad with nothing on it.
    pub const EMPTY: Self = Self {
        image: [[0.0; PAD_SIDE]; PAD_SIDE],
        contact: 0,
        n_lines: 0,
        area_taxels: 0,
        edge_taxels: 0,
        _pad: 0,
        total_force: 0.0,
        area_mm2: 0.0,
        centroid_taxel: [0.0; 2],
        centroid_mm: [0.0; 2],
        second_moments: [0.0; 3],
        principal_axis_rad: 0.0,
        eccentricity: 0.0,
        lines: [HoughLine::EMPTY; MAX_LINES],
    };
}

impl TactileScan {
    /// No scan yet: every pad empty, the link down.
    pub const EMPTY: Self = Self {
        seq: 0,
        frames_dropped: 0,
        board_time_us: 0,
        host_rx_ns: 0,
        publish_ns: 0,
        pads: [PadFeatures::EMPTY; FINGERS],
        link_up: 0,
        _pad2: [0; 7],
    };
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_empty_values_equal_the_defaults_where_there_are_defaults() {
        assert_eq!(FingerFlags::EMPTY, FingerFlags::default());
        assert_eq!(HoughLine::EMPTY, HoughLine::default());
        assert!(PadFeatures::EMPTY.image.iter().flatten().all(|&v| v == 0.0));
        assert_eq!(HandState::EMPTY.recent.newest().map(|r| r.request_id), None);
        assert!(ArmState::EMPTY.joint_rad.iter().all(|q| q.is_nan()));
        assert_eq!(ArmState::EMPTY.outcome, ArmOutcome::None.as_u8());
    }
}
