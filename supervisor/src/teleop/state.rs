//! `teleop/state`: what the mapper did in each cycle, published on shared
//! memory for the consoles and touch pages (shm_layout::teleop). Built from
//! the same facts as `dexctl teleop --json`: the mapper's registration and
//! targets, the cycle's IK report and hold, the decoder's counters.

use dex_runtime::ipc::{Ipc, IpcError, IpcService};
use iceoryx2::port::publisher::Publisher;
use shm_layout::teleop::{TeleopHold, TeleopState, margin};
use shm_layout::{FixedText, monotonic_ns, services};

use super::config::TeleopConfig;
use super::mapper::{Cycle, Hold, Mapper};
use super::registration::Finger;

/// Publishes one [`TeleopState`] per mapper cycle.
pub struct StatePublisher {
    publisher: Publisher<IpcService, TeleopState, ()>,
    sample: TeleopState,
    failures: u64,
}

impl core::fmt::Debug for StatePublisher {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("StatePublisher")
            .field("cycle", &self.sample.cycle)
            .field("failures", &self.failures)
            .finish_non_exhaustive()
    }
}

impl StatePublisher {
    /// The publisher of `teleop/state` on `ipc`, for a mapper run with `cfg`.
    pub fn open(ipc: &Ipc, cfg: &TeleopConfig) -> Result<Self, IpcError> {
        let publisher = ipc.publisher::<TeleopState>(&services::TELEOP_STATE)?;
        let mut sample = TeleopState {
            epoch: dex_runtime::process::start_epoch(),
            margin_width: cfg.margin as f32,
            region_size_m: cfg.region_size_m.map(|s| s * cfg.scale),
            ..TeleopState::default()
        };
        for f in Finger::ALL {
            sample.fingers[f.index()].name = FixedText::new(f.name());
        }
        Ok(Self {
            publisher,
            sample,
            failures: 0,
        })
    }

    /// Publishes cycle number `n` that returned `cycle`; `publish_failures`
    /// is the drive's count, `strangers` the listener's. A failed publish is counted, not fatal (the
    /// robot does not depend on it).
    pub fn publish(
        &mut self,
        mapper: &Mapper,
        cycle: &Cycle,
        n: u64,
        publish_failures: u64,
        strangers: u64,
    ) {
        fill(&mut self.sample, mapper, cycle, n, publish_failures);
        self.sample.stranger = strangers;
        let sent = self
            .publisher
            .loan_uninit()
            .map(|s| s.write_payload(self.sample))
            .map_err(|_| ())
            .and_then(|s| s.send().map_err(|_| ()));
        if sent.is_err() {
            self.failures += 1;
        }
    }

    /// Publishes that failed.
    pub fn failures(&self) -> u64 {
        self.failures
    }
}

/// Fills `s` from one cycle (keeping the last touch position of a lifted
/// finger and the fields set at start).
fn fill(s: &mut TeleopState, mapper: &Mapper, cycle: &Cycle, n: u64, publish_failures: u64) {
    let t = &cycle.targets;
    s.cycle = n;
    s.time_ns = monotonic_ns();
    s.margins = 0;
    let band = s.margin_width;
    for f in Finger::ALL {
        let i = f.index();
        let out = &mut s.fingers[i];
        let touch = mapper.registration().touch(f);
        out.down = u8::from(touch.is_some());
        out.in_margin = 0;
        out.session = 0;
        if let Some(touch) = touch {
            out.session = touch.key.session;
            out.touch_xy = [touch.x, touch.y];
            let edges = edge_bits(touch.x, touch.y, band);
            out.in_margin = u8::from(edges != 0);
            s.margins |= edges;
        }
        let target = t.active[i].or(t.held[i]);
        out.has_target = u8::from(target.is_some());
        out.target_m = target.unwrap_or([0.0; 3]);
        let residual = cycle.report.as_ref().and_then(|r| r.residual_m[i]);
        out.has_residual = u8::from(residual.is_some());
        out.residual_m = residual.unwrap_or(0.0);
    }
    let (kind, text) = match &cycle.hold {
        None => (TeleopHold::None, String::new()),
        Some(h) => (
            match h {
                Hold::EStop => TeleopHold::EStop,
                Hold::Clutch => TeleopHold::Clutch,
                Hold::StaleInput(_) => TeleopHold::StaleInput,
                Hold::Ik(_) => TeleopHold::Ik,
                Hold::Collision(_) => TeleopHold::Collision,
            },
            h.why(),
        ),
    };
    s.hold = kind.as_u8();
    s.hold_text.set(&text);
    s.moved = u8::from(cycle.moved);
    s.region_origin_xy_m = t.origin_xy_m;
    s.region_z_m = t.z_m;
    s.region_yaw_rad = mapper.region_yaw_rad();
    s.scrolling = u8::from(t.scrolling.is_some());
    s.scroll_dir_xy = t.scrolling.unwrap_or([0.0; 2]);
    s.has_ik = u8::from(cycle.report.is_some());
    s.condition_number = cycle.report.as_ref().map_or(0.0, |r| r.condition_number);
    s.manipulability = cycle.report.as_ref().map_or(0.0, |r| r.manipulability);
    let d = mapper.decoder();
    s.frames = d.frames_applied();
    s.bad_packets = d.counters().dropped();
    s.publish_failures = publish_failures;
}

/// The margin bits of a touch at `x`, `y` (normalized) for a band of `m`.
fn edge_bits(x: f32, y: f32, m: f32) -> u8 {
    let mut b = 0;
    if x < m {
        b |= margin::LEFT;
    }
    if x > 1.0 - m {
        b |= margin::RIGHT;
    }
    if y < m {
        b |= margin::TOP;
    }
    if y > 1.0 - m {
        b |= margin::BOTTOM;
    }
    b
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_touch_in_a_corner_is_in_two_margins_and_one_in_the_middle_in_none() {
        assert_eq!(edge_bits(0.02, 0.97, 0.05), margin::LEFT | margin::BOTTOM);
        assert_eq!(edge_bits(0.99, 0.01, 0.05), margin::RIGHT | margin::TOP);
        assert_eq!(edge_bits(0.5, 0.5, 0.05), 0);
    }
}
