//! The calls made inside the real-time loops do not allocate: the hand
//! servo's `fingertip_in_palm`, palm-frame Jacobian, fingertip IK and
//! `forward_into` / `jacobian_into` with buffers made beforehand, and the
//! teleoperation mapper's whole-body IK step (every buffer is made in
//! `WholeBodyIk::new`; steps with every active set, a singular hold, a
//! joint on its limit and an unreachable target). A counting global
//! allocator (per thread, so the test harness's own threads do not count)
//! watches them.

mod common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use common::robot;
use kinematics::{FINGERS, Robot, WholeBodyIk, WholeBodyOptions};
use nalgebra::{DMatrix, Point3, Vector3};

struct Counting;

thread_local! {
    static ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
}

// SAFETY: forwards to the system allocator unchanged; only counts calls.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.with(|n| n.set(n.get() + 1));
        // SAFETY: same contract as ours.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as ours.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.with(|n| n.set(n.get() + 1));
        // SAFETY: same contract as ours.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn allocations_in(f: impl FnOnce()) -> usize {
    let before = ALLOCATIONS.with(Cell::get);
    f();
    ALLOCATIONS.with(Cell::get) - before
}

#[test]
fn servo_loop_calls_do_not_allocate() {
    let r = robot();
    let q = vec![0.2; r.dof()];
    let mut frames = r.new_frames();
    let points = [
        (r.tip_link(0), Point3::origin()),
        (r.tip_link(1), Point3::origin()),
    ];
    let mut jac = DMatrix::zeros(12, r.dof());
    let target = r.fingertip_in_palm(1, &[0.1, 0.6, 0.5, 0.3]);

    let n = allocations_in(|| {
        for f in 0..4 {
            let fq = Robot::finger_q(&q, f);
            std::hint::black_box(r.fingertip_in_palm(f, &fq));
            std::hint::black_box(r.fingertip_jacobian_in_palm(f, &fq));
            std::hint::black_box(r.pad_pose_in_palm(f, &fq));
        }
        std::hint::black_box(r.fingertip_ik(1, &target, &[0.0; 4]).is_ok());
        r.forward_into(&q, &mut frames);
        r.jacobian_into(&frames, &points, &mut jac);
    });
    assert_eq!(n, 0, "{n} allocations in the servo-loop calls");

    // The counter does count: forward() builds a new buffer.
    assert!(allocations_in(|| drop(std::hint::black_box(r.forward(&q)))) > 0);
}

#[test]
fn whole_body_steps_do_not_allocate() {
    let r = robot();
    let mut ik = WholeBodyIk::new(r, WholeBodyOptions::default()).expect("default options");
    let mut q = vec![0.3; r.dof()];
    q[7] = r.limits(7).upper; // a finger joint on its limit
    let here: Vec<Point3<f64>> = (0..FINGERS).map(|f| ik.contact_point(&q, f)).collect();
    let near = |f: usize| Some(here[f] + Vector3::new(0.01, -0.02, 0.005));
    let cases: [[Option<Point3<f64>>; FINGERS]; 4] = [
        [near(0), near(1), near(2), near(3)],
        [None, near(1), None, near(3)],
        [None; FINGERS],
        [Some(Point3::new(3.0, 3.0, 3.0)), None, None, None],
    ];
    let mut reports = 0;
    let n = allocations_in(|| {
        for _ in 0..20 {
            for t in &cases {
                if ik.step(&mut q, t, 0.01).is_ok() {
                    reports += 1;
                }
            }
        }
    });
    assert_eq!(reports, 80, "every step was served");
    assert_eq!(n, 0, "{n} allocations in 80 steps");
}
