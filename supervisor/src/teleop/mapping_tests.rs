//! Unit tests of the touch → target mapping: placement, clutch
//! re-anchoring, edge scrolling and tilt for height.

use super::*;
use crate::teleop::registration::tests::Pad;
use crate::teleop::tilt::gravity_for_pitch;

const TABLE: f64 = 0.1;

struct Rig {
    pad: Pad,
    map: TouchMapping,
    attitude: Option<Attitude>,
}

impl Rig {
    fn new(params: MappingParams) -> Self {
        Self::placed(
            params,
            Placement {
                origin_xy_m: [0.5, 0.0],
                table_z_m: TABLE,
                height_m: 0.1,
                start_targets: None,
            },
        )
    }

    fn placed(params: MappingParams, placement: Placement) -> Self {
        Self {
            pad: Pad::new(),
            map: TouchMapping::new(params, placement),
            attitude: None,
        }
    }

    fn touch(&mut self, t_ms: u64, touches: &[(i32, f32, f32)]) -> Targets {
        let ev = self.pad.frame(t_ms, touches);
        self.map
            .step(&self.pad.reg, &ev, self.attitude, t_ms * 1_000_000)
    }

    fn tick(&mut self, t_ms: u64) -> Targets {
        self.map
            .step(&self.pad.reg, &[], self.attitude, t_ms * 1_000_000)
    }

    fn tilt(&mut self, t_ms: u64, pitch_deg: f64) {
        self.attitude = Some(Attitude {
            g: gravity_for_pitch(pitch_deg),
            received_ns: t_ms * 1_000_000,
        });
    }
}

fn close(a: [f64; 3], b: [f64; 3]) -> bool {
    (0..3).all(|i| (a[i] - b[i]).abs() < 1e-6)
}

fn thumb(t: &Targets) -> [f64; 3] {
    t.active[0].expect("thumb active")
}

#[test]
fn the_first_touches_map_absolutely_into_the_region() {
    let mut r = Rig::new(MappingParams::default());
    let t = r.touch(0, &[(1, 0.5, 0.5), (2, 1.0, 0.0)]);
    assert!(close(thumb(&t), [0.5, 0.0, 0.2]), "{t:?}");
    // Top right: +x by half the region's height, −y by half its width.
    let index = t.active[1].unwrap();
    assert!(close(index, [0.6, -0.15, 0.2]), "{index:?}");
    assert!(!t.clutch_open);
}

#[test]
fn with_start_targets_placing_fingers_anywhere_starts_them_at_the_fingertips() {
    let tips = [
        [0.50, -0.03, 0.21],
        [0.53, 0.0, 0.20],
        [0.50, 0.0, 0.20],
        [0.47, 0.0, 0.20],
    ];
    let mut r = Rig::placed(
        MappingParams::default(),
        Placement {
            origin_xy_m: [0.5, 0.0],
            table_z_m: TABLE,
            height_m: 0.1,
            start_targets: Some(tips),
        },
    );
    // Thumb first, then the others, nowhere near where the tips map.
    let t = r.touch(0, &[(1, 0.9, 0.9)]);
    assert!(close(thumb(&t), tips[0]), "{t:?}");
    let t = r.touch(
        10,
        &[(1, 0.9, 0.9), (2, 0.1, 0.1), (3, 0.2, 0.1), (4, 0.3, 0.1)],
    );
    for (f, tip) in tips.iter().enumerate() {
        assert!(close(t.active[f].unwrap(), *tip), "finger {f}: {t:?}");
    }
    // Then motion is relative: the thumb 0.1 of the width right → 0.03 m to −y.
    let t = r.touch(
        20,
        &[(1, 1.0, 0.9), (2, 0.1, 0.1), (3, 0.2, 0.1), (4, 0.3, 0.1)],
    );
    assert!(close(thumb(&t), [0.5, -0.06, 0.21]), "{t:?}");
    // Tilt moves every finger's height by the same amount, from its own.
    let mut last = t;
    for k in 0..50 {
        r.tilt(30 + 10 * k, 40.0);
        last = r.touch(
            30 + 10 * k,
            &[(1, 1.0, 0.9), (2, 0.1, 0.1), (3, 0.2, 0.1), (4, 0.3, 0.1)],
        );
    }
    let rise = last.active[1].unwrap()[2] - 0.20;
    assert!(rise > 0.005, "rose {rise} m");
    assert!((last.active[0].unwrap()[2] - 0.21 - rise).abs() < 1e-9);
}

#[test]
fn scale_and_yaw_turn_and_shrink_the_region() {
    let mut r = Rig::new(MappingParams {
        scale: 0.5,
        yaw_rad: std::f64::consts::FRAC_PI_2,
        ..MappingParams::default()
    });
    // Surface top → base +y at 90°; half-size region.
    let t = r.touch(0, &[(1, 0.5, 0.0)]);
    assert!(close(thumb(&t), [0.5, 0.05, 0.2]), "{t:?}");
}

#[test]
fn lifting_every_finger_holds_and_putting_them_back_does_not_jump() {
    let mut r = Rig::new(MappingParams::default());
    r.touch(0, &[(1, 0.4, 0.5), (2, 0.6, 0.5)]);
    let before = r.touch(10, &[(1, 0.45, 0.4), (2, 0.65, 0.4)]);
    let t = r.touch(20, &[]);
    assert!(t.clutch_open);
    assert_eq!(t.active, [None; 4]);
    assert_eq!(t.held[0], before.active[0]);
    assert_eq!(t.held[1], before.active[1]);
    // Put down 1 s later (fresh registration), somewhere else entirely.
    let after = r.touch(1020, &[(3, 0.1, 0.9), (4, 0.3, 0.9)]);
    assert!(close(after.active[0].unwrap(), before.active[0].unwrap()));
    assert!(close(after.active[1].unwrap(), before.active[1].unwrap()));
    assert_eq!(after.held, [None; 4]);
    // And motion is relative from there: 0.1 of the width → 0.03 m to −y.
    let moved = r.touch(1030, &[(3, 0.2, 0.9), (4, 0.3, 0.9)]);
    let d = [0, 1, 2].map(|i| moved.active[0].unwrap()[i] - after.active[0].unwrap()[i]);
    assert!(close(d, [0.0, -0.03, 0.0]), "{d:?}");
}

#[test]
fn a_reidentified_finger_continues_from_its_last_target() {
    let mut r = Rig::new(MappingParams::default());
    let t0 = r.touch(0, &[(1, 0.3, 0.5), (2, 0.5, 0.5)]);
    r.touch(10, &[(1, 0.3, 0.5)]);
    let t = r.touch(200, &[(1, 0.3, 0.5), (5, 0.55, 0.45)]);
    assert!(close(t.active[1].unwrap(), t0.active[1].unwrap()));
    assert!(close(thumb(&t), thumb(&t0)), "the thumb did not move");
}

#[test]
fn a_finger_that_never_touched_joins_in_the_shifted_frame() {
    let mut r = Rig::new(MappingParams::default());
    r.touch(0, &[(1, 0.5, 0.5)]);
    r.touch(10, &[]);
    // Re-anchored with an offset: thumb now at (0.2, 0.5) maps to where (0.5, 0.5) did.
    let a = r.touch(1000, &[(2, 0.2, 0.5)]);
    let b = r.touch(1010, &[(2, 0.2, 0.5), (3, 0.4, 0.5)]);
    // The index, new, is 0.2 of the width right of the thumb: 0.06 m to −y.
    let (th, ix) = (thumb(&a), b.active[1].unwrap());
    assert!(close(
        [ix[0] - th[0], ix[1] - th[1], ix[2] - th[2]],
        [0.0, -0.06, 0.0]
    ));
}

#[test]
fn a_finger_lingering_in_the_margin_scrolls_after_the_dwell() {
    let p = MappingParams::default();
    let mut r = Rig::new(p);
    // Move right into the margin (x > 0.95), then stay.
    r.touch(0, &[(1, 0.90, 0.5)]);
    r.touch(100, &[(1, 0.97, 0.5)]);
    let o0 = r.tick(100).origin_xy_m;
    let mut t = r.tick(590);
    assert_eq!(t.scrolling, None, "not before 0.5 s in the margin");
    assert_eq!(t.origin_xy_m, o0);
    t = r.tick(1100);
    // Right is −y; 0.5 s of scrolling at 0.05 m/s.
    assert_eq!(t.scrolling, Some([0.0, -1.0]));
    assert!(
        (t.origin_xy_m[1] - (o0[1] - 0.025)).abs() < 1e-9,
        "{:?}",
        t.origin_xy_m
    );
    // The finger's target moves with the region.
    let before = thumb(&t);
    t = r.tick(1200);
    assert!((thumb(&t)[1] - (before[1] - 0.005)).abs() < 1e-9);
    // Leaving the margin stops it.
    t = r.touch(1300, &[(1, 0.9, 0.5)]);
    assert_eq!(t.scrolling, None);
    let o = t.origin_xy_m;
    assert_eq!(r.tick(2000).origin_xy_m, o);
}

#[test]
fn scrolling_follows_the_last_non_zero_velocity_and_stops_on_lift() {
    let mut r = Rig::new(MappingParams::default());
    // At the right edge, moving up (y decreasing): scrolls along +x.
    r.touch(0, &[(1, 0.98, 0.6)]);
    r.touch(100, &[(1, 0.98, 0.5)]);
    r.touch(200, &[(1, 0.98, 0.5)]);
    let t = r.tick(800);
    assert_eq!(t.scrolling, Some([1.0, 0.0]));
    // Lifting stops it (and the clutch holds).
    let t = r.touch(900, &[]);
    assert_eq!(t.scrolling, None);
    let o = t.origin_xy_m;
    assert_eq!(r.tick(1500).origin_xy_m, o);
}

#[test]
fn a_finger_in_the_margin_that_never_moved_does_not_scroll() {
    let mut r = Rig::new(MappingParams::default());
    r.touch(0, &[(1, 0.01, 0.5)]);
    assert_eq!(r.tick(2000).scrolling, None);
}

#[test]
fn tilting_beyond_the_dead_zone_raises_at_the_tilt_speed_up_to_the_maximum() {
    let mut r = Rig::new(MappingParams::default());
    r.touch(0, &[(1, 0.5, 0.5)]);
    // Filter settled at 30°: α = 1 would be instantaneous; feed many samples.
    for t in 1..=60 {
        r.tilt(t, 30.0);
        r.tick(t);
    }
    let z0 = r.tick(60).z_m;
    r.tilt(100, 30.0);
    let t = r.tick(100);
    assert_eq!(t.vertical, 1);
    assert!(
        (t.z_m - (z0 + 0.03 * 0.04)).abs() < 1e-9,
        "{} {}",
        t.z_m,
        z0
    );
    assert!((thumb(&t)[2] - t.z_m).abs() < 1e-12);
    // Long enough to pass the maximum: clamped at table + 0.25.
    for k in 1..=1000 {
        r.tilt(100 + 10 * k, 30.0);
        r.tick(100 + 10 * k);
    }
    assert!((r.tick(10_100).z_m - (TABLE + 0.25)).abs() < 1e-12);
}

#[test]
fn tilting_down_lowers_to_the_table_and_the_dead_zone_holds() {
    let mut r = Rig::new(MappingParams::default());
    r.touch(0, &[(1, 0.5, 0.5)]);
    for t in 1..=60 {
        r.tilt(t, 10.0);
        r.tick(t);
    }
    let z = r.tick(60).z_m;
    r.tilt(80, 10.0);
    assert_eq!(r.tick(80).z_m, z, "10° is inside the ±15° dead zone");
    for k in 1..=1000 {
        r.tilt(80 + 10 * k, -40.0);
        r.tick(80 + 10 * k);
    }
    let t = r.tick(10_080);
    assert_eq!(t.vertical, -1);
    assert!((t.z_m - TABLE).abs() < 1e-12);
}

#[test]
fn a_stale_attitude_or_an_open_clutch_does_not_move_the_height() {
    let mut r = Rig::new(MappingParams::default());
    r.touch(0, &[(1, 0.5, 0.5)]);
    for t in 1..=60 {
        r.tilt(t, 40.0);
        r.tick(t);
    }
    let z = r.tick(60).z_m;
    // No sample for more than stale_s (0.1 s): level.
    let t = r.tick(300);
    assert_eq!((t.vertical, t.pitch_deg), (0, None));
    assert_eq!(t.z_m, z);
    // Clutch open: tilted and fresh, but nothing moves.
    r.touch(310, &[]);
    r.tilt(320, 40.0);
    let t = r.tick(320);
    r.tilt(900, 40.0);
    assert_eq!(r.tick(900).z_m, t.z_m);
}

#[test]
fn the_initial_height_is_clamped_to_the_range() {
    let placement = Placement {
        origin_xy_m: [0.0, 0.0],
        table_z_m: 0.0,
        height_m: 3.0,
        start_targets: None,
    };
    let mut m = TouchMapping::new(MappingParams::default(), placement);
    let reg = Registration::new(Default::default());
    assert_eq!(m.step(&reg, &[], None, 0).z_m, 0.25);
}
