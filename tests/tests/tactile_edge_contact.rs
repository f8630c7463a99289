//! A fingertip pressed onto a block's edge, end to end: the emulated board
//! (hw_emu's tactile_board, in this test's process, over a real PTY) reads
//! the pad image from a world this test controls; tactile_ctl runs as the
//! real binary on the PTY's slave side. The edge shows as a Hough line at
//! its angle and an elongated patch along it; lifting the block clears the
//! contact; `tactile/contact` fires on both, waking a listener that blocks.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use dex_runtime::ipc::Ipc;
use dex_tests::{PrefixGuard, Proc, unique_prefix, wait_until};
use hw_emu::tactile_board::{self, BoardConfig};
use hw_emu::world::{World, rig::rig_model};
use iceoryx2::prelude::EventActivation;
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use nix::sys::signal::Signal;
use serialport::SerialPort;
use shm_layout::services;
use shm_layout::tactile::{TactileScan, contact_event_id};

const MM: f64 = 0.001;
/// Half the block's side (m).
const H: f64 = 0.015;
/// The edge's direction on the pad, from the pad's x (column) axis.
const EDGE_DEG: f64 = 120.0;

fn world() -> World {
    let text = "[table]\ntop_height = 0.0\nsize = [1.0, 1.0]\n[contact]\ngravity = 0.0\n\
                [[object]]\nname = \"block\"\nposition = [0.5, 0.3]\nmass = 0.1\n\
                kind = \"block\"\nsize = [0.03, 0.03, 0.03]\n";
    let mut w = World::from_toml_str(text, rig_model()).expect("world text");
    let mut q = [0.0; 22];
    q[..3].copy_from_slice(&[0.5, 0.0, 0.3]);
    w.set_joints(&q);
    w.step(0.004);
    w
}

/// The block with one edge pressed `depth` into the thumb's pad, through
/// the pad's centre, along `EDGE_DEG`.
fn edge_pose(w: &World, depth: f64) -> Isometry3<f64> {
    // An edge along the pad's y axis is a block turned 45° about y; then
    // turn it about the pad normal so the edge runs along EDGE_DEG.
    let rot = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), (EDGE_DEG - 90.0).to_radians())
        * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), std::f64::consts::FRAC_PI_4);
    let centre = Translation3::new(8.0 * MM, 8.0 * MM, H * 2f64.sqrt() - depth);
    w.pad_pose(0) * Isometry3::from_parts(centre, rot) * Isometry3::translation(0.0, 0.0, -H)
}

/// Angle between two line directions or normals, degrees, in [0, 90].
fn line_angle_diff(a_deg: f64, b_deg: f64) -> f64 {
    let d = (a_deg - b_deg).rem_euclid(180.0);
    d.min(180.0 - d)
}

#[test]
fn an_edge_pressed_into_a_pad_gives_a_line_at_its_angle_and_contact_events() {
    let prefix = unique_prefix("tactedge");
    let _guard = PrefixGuard(prefix.clone());
    let dir = tempfile::tempdir().expect("temp dir");

    let world = Arc::new(Mutex::new(world()));
    let (master, slave) = serialport::TTYPort::pair().expect("pty pair");
    let slave_path = slave.name().expect("slave name");
    drop(slave);
    let stop = Arc::new(AtomicBool::new(false));
    let board = {
        let (world, stop) = (world.clone(), stop.clone());
        std::thread::spawn(move || {
            tactile_board::serve(master, world, &stop, BoardConfig::default())
        })
    };
    let mut ctl = Proc::spawn(
        "tactile_ctl",
        &["--port", &slave_path, "--rate", "200"],
        &prefix,
        dir.path(),
    );

    let ipc = Ipc::open("tactile_test", &prefix).expect("ipc");
    let scans = ipc
        .subscriber::<TactileScan>(&services::TACTILE_SCAN)
        .expect("subscriber");
    let listener = ipc.listener(&services::TACTILE_CONTACT).expect("listener");
    let mut latest: Option<TactileScan> = None;
    let poll = |latest: &mut Option<TactileScan>| {
        while let Ok(Some(s)) = scans.receive() {
            *latest = Some(*s);
        }
    };

    // Nothing on the pads: scans arrive, tared, with no contact.
    assert!(
        wait_until(Duration::from_secs(20), || {
            poll(&mut latest);
            latest.is_some()
        }),
        "no tactile/scan; tactile_ctl stderr:\n{}",
        ctl.stderr()
    );
    let idle = latest.expect("a scan");
    assert!(
        idle.pads.iter().all(|p| p.contact == 0),
        "{:?}",
        idle.pads[0]
    );

    // Press the edge in, 0.8 mm deep.
    {
        let mut w = world.lock().expect("world");
        let pose = edge_pose(&w, 0.8 * MM);
        w.place_object(0, pose);
    }
    let onset = contact_event_id(0, true);
    let mut events = Vec::new();
    // The listener blocks until the event wakes it.
    let woke = Instant::now();
    while Instant::now() - woke < Duration::from_secs(10) && !events.contains(&onset) {
        let _ = listener.timed_wait(
            |a: EventActivation| events.push(a.id.as_value()),
            Duration::from_secs(1),
        );
    }
    assert!(events.contains(&onset), "no onset event: {events:?}");
    assert!(wait_until(Duration::from_secs(5), || {
        poll(&mut latest);
        latest.is_some_and(|s| s.pads[0].contact == 1 && s.pads[0].n_lines > 0)
    }));
    let pressed = latest.expect("a scan");
    let pad = &pressed.pads[0];
    let normal = f64::from(pad.lines[0].theta_rad).to_degrees();
    eprintln!(
        "pressed: lines {:?}, axis {:.1}°, eccentricity {:.3}, area {}, force {:.0}",
        &pad.lines[..usize::from(pad.n_lines)],
        f64::from(pad.principal_axis_rad).to_degrees(),
        pad.eccentricity,
        pad.area_taxels,
        pad.total_force
    );
    assert!(
        line_angle_diff(normal, EDGE_DEG - 90.0) <= 5.0,
        "line normal {normal:.1}° for an edge along {EDGE_DEG}°: {:?}",
        pad.lines
    );
    let axis = f64::from(pad.principal_axis_rad).to_degrees();
    assert!(
        line_angle_diff(axis, EDGE_DEG) <= 5.0,
        "principal axis {axis:.1}°"
    );
    assert!(pad.eccentricity > 0.9, "{}", pad.eccentricity);
    // Through the pad's centre (taxel coordinates 7.5, 7.5).
    assert!(
        (pad.centroid_taxel[0] - 7.5).abs() < 1.5 && (pad.centroid_taxel[1] - 7.5).abs() < 1.5,
        "{:?}",
        pad.centroid_taxel
    );
    assert!(pressed.pads[1..].iter().all(|p| p.contact == 0));

    // Lift it clear.
    {
        let mut w = world.lock().expect("world");
        let pose = edge_pose(&w, -20.0 * MM);
        w.place_object(0, pose);
    }
    let offset = contact_event_id(0, false);
    let woke = Instant::now();
    while Instant::now() - woke < Duration::from_secs(10) && !events.contains(&offset) {
        let _ = listener.timed_wait(
            |a: EventActivation| events.push(a.id.as_value()),
            Duration::from_secs(1),
        );
    }
    assert!(events.contains(&offset), "no offset event: {events:?}");
    assert!(wait_until(Duration::from_secs(5), || {
        poll(&mut latest);
        latest.is_some_and(|s| s.pads[0].contact == 0 && s.pads[0].total_force == 0.0)
    }));
    assert_eq!(
        events
            .iter()
            .filter(|&&e| e == onset || e == offset)
            .count(),
        2,
        "one onset, one offset: {events:?}"
    );

    ctl.signal(Signal::SIGTERM);
    let status = ctl
        .wait_exit(Duration::from_secs(10))
        .expect("tactile_ctl exits");
    assert!(status.success(), "stderr:\n{}", ctl.stderr());
    stop.store(true, Ordering::Relaxed);
    assert!(board.join().expect("board thread").is_ok());
}
