//! A plain GOTO on a finger whose node still reports a fault bit it is
//! held for (here bit 2, joint limit: the node's PIP stops at 1.0 rad, short
//! of the model's limit, and every command beyond it latches the bit
//! again). The request clears the bits as it starts; the node reports them
//! again at once. The GOTO arrives inside the clear's grace, yet it must not
//! end `reached`: it is held, and fails naming the bits, as a trajectory
//! does.

mod hand_support;

use dex_tests::wait_until;
use hand_ctl::protocol::fault_bit;
use hand_support::{HandRig, world};
use shm_layout::hand::{HandCommand, HandCommandKind, Outcome};
use std::time::Duration;

const START: [[f64; 4]; 4] = [[0.0, 0.1, 0.1, 0.1]; 4];

fn goto_pip(pip: f64) -> HandCommand {
    let mut c = HandCommand::new(0, HandCommandKind::Goto);
    c.finger_mask = 0b0010;
    c.target_rad[1] = [0.0, 0.1, pip, 0.1];
    c
}

#[test]
fn a_goto_on_a_node_that_keeps_reporting_a_fault_bit_is_held_and_fails_naming_it() {
    let rig = HandRig::start_with(250.0, world("default.toml"), START, &[], |c| {
        c.params[1].upper_rad[2] = 1.0;
    });
    // Up to the node's own limit: no bit.
    let s = rig.send(goto_pip(0.995), 10.0);
    assert_eq!(s.outcome, Outcome::Reached.as_u8(), "{:?}", s.message);
    // 1.012 rad is within the goto's tolerance of where the finger stops,
    // and beyond the node's limit: each command latches bit 2.
    let _ = rig.send(goto_pip(1.012), 10.0);
    assert!(
        wait_until(Duration::from_secs(2), || rig.next_state().node[1]
            .fault_bits
            & fault_bit::JOINT_LIMIT
            != 0),
        "the node reports the joint-limit bit"
    );
    // The same goto again: the bit is cleared as it starts and comes back.
    let s = rig.send(goto_pip(1.012), 10.0);
    assert_eq!(s.outcome, Outcome::Failed.as_u8(), "{:?}", s.message);
    assert_eq!(
        s.message.as_str(),
        "finger 1 faulted and held (joint limit (bit 2)); the others: arrived"
    );
    assert_eq!(s.finger_outcome[1], Outcome::Failed.as_u8());
    let st = rig.next_state();
    assert_eq!(st.fingers[1].frozen, 1, "finger 1 is held");
    assert_eq!(st.fingers[1].held_for, fault_bit::JOINT_LIMIT);
    // Ended after the grace, not in the cycle it arrived.
    let grace = (hand_ctl::servo::CLEAR_GRACE_S * 250.0).round() as u64;
    assert!(
        s.ended_cycle - s.accepted_cycle >= grace,
        "ended {} cycles after it started, inside the {grace}-cycle grace",
        s.ended_cycle - s.accepted_cycle
    );
}
