//! The last word on every command, whoever asked for it: each cycle the
//! desired angles are moved inside the joint limits, and a joint whose
//! flexor (extensor) is over the tendon force limit is not driven further
//! into flexion (extension) than where it is measured. Faulted fingers and
//! the emergency stop are handled before this, in [`super::Servo::step`].
//! Which joints were clamped and held this cycle is kept per finger for
//! `hand/state` and for the outcome of the request that drove them.

use shm_layout::{FINGERS, JOINTS_PER_FINGER};

use super::{Inputs, Servo};

/// Applies the limits to `s.desired` in place.
pub fn apply(s: &mut Servo, inputs: &Inputs) {
    let limit = s.cfg.tendon_limit_n;
    for f in 0..FINGERS {
        s.clamped[f] = 0;
        s.tendon_held[f] = 0;
        for j in 0..JOINTS_PER_FINGER {
            let (lo, hi) = s.limits[f][j];
            let mut d = s.desired[f][j];
            if !d.is_finite() {
                d = inputs.joint_rad[f][j];
            }
            let clamped = d.clamp(lo, hi);
            if clamped != d {
                s.limit_clamps += 1;
                s.clamped[f] |= 1 << j;
            }
            d = clamped;
            let q = inputs.joint_rad[f][j];
            let flexor_over = inputs.flexor_n[f][j] > limit && d > q;
            let extensor_over = inputs.extensor_n[f][j] > limit && d < q;
            if flexor_over || extensor_over {
                d = q.clamp(lo, hi);
                s.tendon_limit_hits += 1;
                s.tendon_held[f] |= 1 << j;
            }
            s.desired[f][j] = d;
        }
    }
}
