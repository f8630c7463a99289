//! `clear`: after CONTROL's clear-fault flag went out to the nodes of its
//! mask, waits for them to report no fault bits (they answer with STATUS on
//! the change, or at 10 Hz); fails at its deadline naming what a node still
//! reports.

use shm_layout::FingerMask;
use shm_layout::hand::Outcome;

use super::{End, StepView};
use crate::servo::{Inputs, bit_names, msg};

/// Waiting for the nodes of `mask` to report no fault bits.
#[derive(Debug, Clone, Copy)]
pub(crate) struct ClearWait {
    pub(crate) mask: FingerMask,
    /// Cycle at which it fails.
    pub(crate) deadline: u64,
    /// Cycle the flag went out.
    pub(crate) since: u64,
}

impl ClearWait {
    pub(super) fn step(&mut self, v: &mut StepView<'_>, inp: &Inputs) -> Option<End> {
        let cycle = v.now.cycle;
        let left = self
            .mask
            .iter()
            .find(|&f| inp.fault_bits[f] != 0 || (inp.faulted[f] && v.frozen.has(f)));
        let waited = cycle.saturating_sub(self.since);
        match left {
            None if waited > v.cfg.contact_lag_cycles as u64 => {
                Some((Outcome::Reached, msg(format_args!("fault bits cleared"))))
            }
            Some(f) if cycle >= self.deadline => {
                let bits = inp.fault_bits[f];
                let note = if bits != 0 {
                    msg(format_args!("finger {f} still reports {}", bit_names(bits)))
                } else {
                    msg(format_args!(
                        "finger {f}: its node is still faulted (silent or in fault state)"
                    ))
                };
                Some((Outcome::Failed, note))
            }
            _ => None,
        }
    }
}
