//! GUARDED MOVEs through the real hand_ctl over cannelloni, on the default
//! world's cylinder. The paper's Figure 5: thumb and index each run a
//! tactile-guarded move, the index starting later; each finger stops at its
//! own contact while the other goes on. Tactile contact comes from
//! `tactile/scan`, published here from the emulated pads (a stand-in for
//! tactile_ctl: contact when something touches the pad). Force- and
//! position-guarded moves stop the same way without the tactile process.
#![allow(clippy::needless_range_loop)]

mod hand_support;

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use dex_runtime::ipc::Ipc;
use hand_support::{HandRig, arm_over, robot, world};
use hw_emu::world::World;
use nalgebra::Vector3;
use shm_layout::hand::{ContactKind, HandCommand, HandCommandKind, Outcome, RequestStatus};
use shm_layout::tactile::TactileScan;

fn hand_at_cylinder() -> World {
    let mut w = world("default.toml");
    let i = w.object_index("cylinder").expect("cylinder");
    let at = w.objects()[i].pose.translation.vector + Vector3::new(0.0, 0.0, 0.05);
    w.set_arm_joints(&arm_over(&robot(), at));
    w
}

const OPEN: [[f64; 4]; 4] = [[0.0, -0.17, 0.0, 0.0]; 4];

/// Publishes `tactile/scan` every 5 ms from the emulated pads until dropped.
struct PadPublisher {
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl PadPublisher {
    fn start(prefix: &str, world: Arc<Mutex<World>>) -> Self {
        let stop = Arc::new(AtomicBool::new(false));
        let (p, s) = (prefix.to_string(), stop.clone());
        let thread = std::thread::spawn(move || {
            let ipc = Ipc::open("tactile_ctl", &p).expect("ipc");
            let publisher = ipc
                .publisher::<TactileScan>(&shm_layout::services::TACTILE_SCAN)
                .expect("tactile/scan");
            let mut seq = 0;
            while !s.load(Ordering::SeqCst) {
                let mut scan = TactileScan {
                    seq,
                    host_rx_ns: shm_layout::monotonic_ns(),
                    publish_ns: shm_layout::monotonic_ns(),
                    link_up: 1,
                    ..TactileScan::EMPTY
                };
                {
                    let w = world.lock().expect("world");
                    for f in 0..4 {
                        scan.pads[f].contact = u8::from(hand_support::pad_touches(&w, f));
                    }
                }
                let _ = publisher.send_copy(scan);
                seq += 1;
                std::thread::sleep(Duration::from_millis(5));
            }
        });
        Self {
            stop,
            thread: Some(thread),
        }
    }
}

impl Drop for PadPublisher {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn guarded(kind: ContactKind, finger: usize, pip: f64, duration_s: f64) -> HandCommand {
    let mut c = HandCommand::new(0, HandCommandKind::Guarded);
    c.contact = kind.as_u8();
    c.finger_mask = 1 << finger;
    c.target_rad[finger] = [0.0, -0.17, pip, 0.0];
    c.duration_s = duration_s;
    c
}

fn send_in_thread(prefix: &str, c: HandCommand) -> std::thread::JoinHandle<RequestStatus> {
    let p = prefix.to_string();
    std::thread::spawn(move || {
        hand_ctl::cli::send_and_wait(&p, c, Duration::from_secs(20)).expect("guarded move")
    })
}

#[test]
fn figure_5_two_tactile_guarded_moves_each_finger_stops_at_its_own_contact() {
    let rig = HandRig::start_at(100.0, hand_at_cylinder(), OPEN, &[]);
    let _pads = PadPublisher::start(&rig.prefix, rig.world.clone());
    // stop0 (thumb) from tick 1, stop1 (index) from tick 5 of 100 ms.
    let stop0 = send_in_thread(&rig.prefix, guarded(ContactKind::Tactile, 0, 1.2, 2.0));
    std::thread::sleep(Duration::from_millis(400));
    let stop1 = send_in_thread(&rig.prefix, guarded(ContactKind::Tactile, 1, 1.2, 2.0));
    // Whichever stops first, the other finger is still moving then.
    let (first, second, f_first, f_second) = loop {
        if stop0.is_finished() {
            break (stop0, stop1, 0, 1);
        }
        if stop1.is_finished() {
            break (stop1, stop0, 1, 0);
        }
        std::thread::sleep(Duration::from_millis(2));
    };
    let at_first = rig.emu();
    let first = first.join().expect("first");
    let second = second.join().expect("second");
    for (s, f) in [(&first, f_first), (&second, f_second)] {
        assert_eq!(
            s.outcome,
            Outcome::Contact.as_u8(),
            "finger {f}: {:?}",
            s.message
        );
        assert_eq!(s.finger_outcome[f], Outcome::Contact.as_u8());
    }
    let after = rig.emu();
    assert!(
        after[f_second].q_rad[2] > at_first[f_second].q_rad[2] + 0.05,
        "finger {f_second} went on after finger {f_first} stopped: PIP {:.3} → {:.3}",
        at_first[f_second].q_rad[2],
        after[f_second].q_rad[2]
    );
    // Each stopped at its contact: short of the 1.2 rad target, pads pressed, nothing pushed in.
    std::thread::sleep(Duration::from_millis(300));
    let settled = rig.emu();
    for f in [0, 1] {
        assert!(
            settled[f].q_rad[2] < 1.0,
            "finger {f} stopped short of its target: {}",
            settled[f].q_rad[2]
        );
        assert!(
            (settled[f].q_rad[2] - after[f].q_rad[2]).abs() < 0.02,
            "finger {f} holds where it stopped"
        );
    }
    let depth = rig.deepest_contact_m();
    assert!(depth < 2.5e-3, "{:.2} mm into the cylinder", depth * 1e3);
}

#[test]
fn force_and_position_guarded_moves_stop_on_the_cylinder_and_reach_in_free_space() {
    let rig = HandRig::start_at(100.0, hand_at_cylinder(), OPEN, &[]);
    let s = rig.send(guarded(ContactKind::Force, 1, 1.2, 2.0), 20.0);
    assert_eq!(s.outcome, Outcome::Contact.as_u8(), "{:?}", s.message);
    assert!(rig.emu()[1].q_rad[2] < 1.0);
    assert!(
        rig.deepest_contact_m() < 2.5e-3,
        "force contact stops the index at the surface"
    );
    let s = rig.send(guarded(ContactKind::Position, 0, 1.2, 2.0), 20.0);
    assert_eq!(s.outcome, Outcome::Contact.as_u8(), "{:?}", s.message);
    assert!(rig.emu()[0].q_rad[2] < 1.0);
    // Position contact is the tip lagging its target by 8 mm: the thumb has pressed in
    // as far as its torque limit allows, and no further.
    assert!(
        rig.deepest_contact_m() < 6e-3,
        "{:.2} mm",
        rig.deepest_contact_m() * 1e3
    );
}

#[test]
fn a_guarded_move_in_free_space_is_reached() {
    let rig = HandRig::start(world("default.toml"), OPEN, &[]);
    let s = rig.send(guarded(ContactKind::Force, 2, 0.8, 1.0), 20.0);
    assert_eq!(s.outcome, Outcome::Reached.as_u8(), "{:?}", s.message);
    assert_eq!(s.finger_outcome[2], Outcome::Reached.as_u8());
    assert!((rig.emu()[2].q_rad[2] - 0.8).abs() < 0.05);
    assert_eq!(rig.deepest_contact_m(), 0.0);
}

#[test]
fn hand_ctl_refuses_nan_negative_and_absurd_numbers_naming_the_field() {
    // Requests straight onto hand/command, past any command line: hand_ctl
    // checks what it receives itself.
    let rig = HandRig::start(world("default.toml"), [[0.0, 0.1, 0.1, 0.1]; 4], &[]);
    let guarded = |threshold: f64, duration_s: f64| {
        let mut c = HandCommand::new(0, HandCommandKind::Guarded);
        c.contact = ContactKind::Force.as_u8();
        c.finger_mask = 0b0010;
        c.target_rad[1] = [0.0, 0.5, 0.5, 0.2];
        c.force_threshold_n = threshold;
        c.duration_s = duration_s;
        c
    };
    for (c, expect) in [
        (
            guarded(f64::NAN, 1.0),
            "force_threshold_n NaN N is not a finite number",
        ),
        (guarded(-1.0, 1.0), "force_threshold_n -1 N is negative"),
        (
            guarded(1.5, f64::NAN),
            "duration_s NaN s is not a finite number",
        ),
        (
            guarded(1.5, 1e300),
            "duration_s 1e300 s is over the 600 s limit",
        ),
    ] {
        let s = rig.send(c, 5.0);
        assert_eq!(
            s.outcome,
            Outcome::Failed.as_u8(),
            "{expect}: {:?}",
            s.message
        );
        assert_eq!(s.message.as_str(), expect);
    }
    let q = rig.emu()[1].q_rad;
    assert!((q[1] - 0.1).abs() < 1e-3, "nothing moved: {q:?}");
}
