//! The hard loop allocates nothing after start-up: a counting global
//! allocator counts every allocation made on the servo thread while it runs
//! cycles — with real shared-memory ports, a bus to responding nodes, and
//! every primitive requested in turn.
//!
//! One exception is iceoryx2's, not ours: iceoryx2 0.10 boxes a 48-byte
//! `Rc` for the shared state of every sample it loans
//! (`ChunkMutSharedState::new` in `Publisher::loan_uninit`, which
//! `send_copy` calls), so each `hand/state` sample (and the one the loop
//! loans and drops to warm its caches before each cycle) and each heartbeat
//! costs one small allocation inside iceoryx2. The test counts those apart
//! and checks there is at most one per loaned sample and nothing else.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Duration;

use hand_ctl::bus::{CanBus, loopback};
use hand_ctl::poses::PoseLibrary;
use hand_ctl::process::{LoopConfig, Ports, ServoLoop};
use hand_ctl::protocol::{self, Message};
use hand_ctl::servo::{Servo, ServoConfig};
use shm_layout::hand::{ContactKind, HandCommand, HandCommandKind};

struct Counting;
static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);
/// Allocations of the size and alignment of iceoryx2's per-sample `Rc`.
static SAMPLE_RCS: AtomicU64 = AtomicU64::new(0);

fn count(layout: Layout) {
    if COUNTING.with(Cell::get) {
        if layout.size() == 48 && layout.align() == 8 {
            SAMPLE_RCS.fetch_add(1, Ordering::Relaxed);
        } else {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
    }
}
thread_local! {
    static COUNTING: Cell<bool> = const { Cell::new(false) };
}

// SAFETY: forwards to the system allocator; only counts.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count(layout);
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if COUNTING.with(Cell::get) {
            // A realloc is never iceoryx2's sample Rc: count it as ours.
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// Four nodes that follow their commands at once and answer every SYNC.
fn nodes(mut bus: loopback::Loopback, stop: Arc<AtomicBool>) {
    let mut q = [[0.0, 0.2, 0.2, 0.2]; 4];
    while !stop.load(Ordering::Relaxed) {
        let Ok(Some(f)) = bus.recv_timeout(Duration::from_millis(5)) else {
            continue;
        };
        match protocol::decode(&f) {
            Ok(Message::Sync { .. }) => {
                for finger in 0..4u8 {
                    let fi = usize::from(finger);
                    let msgs = [
                        Message::JointState {
                            finger,
                            angle_rad: q[fi],
                        },
                        Message::FlexorForce {
                            finger,
                            force_n: [5.0 + q[fi][1] * 2.0; 4],
                        },
                        Message::ExtensorForce {
                            finger,
                            force_n: [5.0; 4],
                        },
                    ];
                    for m in msgs {
                        let _ = bus.send(&protocol::encode(&m).frame);
                    }
                }
            }
            Ok(Message::PositionCmd { finger, target_rad }) => q[usize::from(finger)] = target_rad,
            _ => {}
        }
    }
}

#[test]
fn the_servo_loop_allocates_nothing_after_start_up() {
    let prefix = format!("tnoalloc{}", std::process::id());
    let ipc = dex_runtime::ipc::Ipc::open("hand_ctl", &prefix).expect("ipc");
    let ports = Ports::open(&ipc).expect("ports");
    // The heartbeat and e-stop watch the runner would lend the loop.
    let mut cx = dex_runtime::runner::RunContext::new(&ipc, "hand_ctl", true).expect("context");
    let (host, node) = loopback::pair();
    let stop = Arc::new(AtomicBool::new(false));
    let t = {
        let stop = stop.clone();
        std::thread::spawn(move || nodes(node, stop))
    };
    let robot =
        kinematics::Robot::from_urdf_file(&kinematics::Robot::default_model_path()).expect("robot");
    let poses = PoseLibrary::load_for(&PoseLibrary::default_path(), &robot).expect("poses");
    let cfg = ServoConfig {
        rate_hz: 1000.0,
        ..ServoConfig::default()
    };
    let mut lp = ServoLoop::start(
        host,
        ports,
        LoopConfig::at(1000.0),
        Duration::from_secs(2),
        |q| Servo::new(cfg, robot, poses, q),
    )
    .expect("start");
    let commands = ipc
        .publisher::<HandCommand>(&shm_layout::services::HAND_COMMAND)
        .expect("command publisher");
    for _ in 0..300 {
        lp.cycle(&mut cx, shm_layout::monotonic_ns())
            .expect("warm-up cycle");
    }
    let tip = lp.servo().tip(1, &[0.1, 0.5, 0.5, 0.3]);
    let mut requests = Vec::new();
    let mut id = 100;
    for kind in HandCommandKind::ALL {
        id += 1;
        let mut c = HandCommand::new(id, *kind);
        c.finger_mask = 0b0110;
        c.joint_mask = 0x0660;
        c.tendon_mask = 0x0220;
        c.force_threshold_n = 1.0;
        c.duration_s = 0.1;
        c.contact = ContactKind::Force.as_u8();
        c.target_rad = [[0.05, 0.6, 0.6, 0.4]; 4];
        c.tip_m[1] = [tip.x, tip.y, tip.z];
        c.tip_m[2] = {
            let p = lp.servo().tip(2, &[0.0, 0.4, 0.4, 0.3]);
            [p.x, p.y, p.z]
        };
        c.pose.set("fist");
        requests.push(c);
    }
    let mut cycles = 0;
    for c in &requests {
        commands.send_copy(*c).expect("publish");
        COUNTING.with(|x| x.set(true));
        for _ in 0..150 {
            lp.cycle(&mut cx, shm_layout::monotonic_ns())
                .expect("cycle");
            cycles += 1;
        }
        COUNTING.with(|x| x.set(false));
    }
    stop.store(true, Ordering::Relaxed);
    let _ = t.join();
    let n = ALLOCATIONS.load(Ordering::Relaxed);
    let rcs = SAMPLE_RCS.load(Ordering::Relaxed);
    assert!(lp.servo().cycle() > 1500);
    assert_eq!(n, 0, "{n} allocations in {cycles} servo cycles");
    // Per cycle one hand/state sample sent and one loaned and dropped by the
    // cache warm-up; a heartbeat at 10 Hz (1000 Hz loop: every 100 cycles).
    let loaned = 2 * cycles + cycles / 100 + 2;
    assert!(
        rcs <= loaned,
        "{rcs} small allocations for {loaned} loaned samples"
    );
}
