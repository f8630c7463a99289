//! The chain and the decoder never allocate per scan: a counting global
//! allocator watches one busy scan go through the decoder and every filter
//! of the chain, after everything was set up. Only the test's own thread is
//! counted: the harness's threads may allocate at any time (a loaded
//! machine made that happen inside the window once).

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicUsize, Ordering};

use tactile_ctl::calibration::Calibration;
use tactile_ctl::chain::{Chain, ChainConfig, FilterKind, empty_features};
use tactile_ctl::protocol::{BoardMsg, Decoder, Encoder, PAD_TAXELS, PADS};

struct Counting;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

thread_local! {
    static COUNTING: Cell<bool> = const { Cell::new(false) };
}

fn count() {
    // `try_with`: the allocator also runs while thread-locals are torn down.
    if COUNTING.try_with(Cell::get).unwrap_or(false) {
        ALLOCATIONS.fetch_add(1, Ordering::SeqCst);
    }
}

// SAFETY: forwards to the system allocator, only counting calls.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count();
        // SAFETY: same contract as ours.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as ours.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count();
        // SAFETY: same contract as ours.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn decoding_and_processing_a_scan_does_not_allocate() {
    let mut raw = [[30u16; PAD_TAXELS]; PADS];
    for (i, v) in raw[1].iter_mut().enumerate() {
        let (x, y) = ((i % 16) as i32, (i / 16) as i32);
        if (x - y).abs() <= 1 {
            *v = 1500; // a pressed edge
        }
    }
    raw[2][40] = 3000; // a point
    let frame = Encoder::new()
        .encode(&BoardMsg::Scan {
            seq: 1,
            board_time_us: 2,
            pads: raw,
        })
        .expect("encode")
        .to_vec();
    let mut garbled = frame.clone();
    garbled.insert(0, 0x17);
    for filter in [FilterKind::Median, FilterKind::Mean, FilterKind::None] {
        let mut chain = Chain::new(
            ChainConfig {
                filter,
                ..ChainConfig::default()
            },
            Calibration::unity(),
        );
        let mut dec = Decoder::<BoardMsg>::new();
        let mut out = Box::new([empty_features(); PADS]);
        let mut changes = [None; PADS];
        chain.begin_tare(1);
        chain.process(&[[30; PAD_TAXELS]; PADS], &mut out, &mut changes);

        let before = ALLOCATIONS.load(Ordering::SeqCst);
        COUNTING.with(|c| c.set(true));
        let mut contacts = 0;
        for bytes in [&frame[..], &garbled[..]] {
            let mut input = bytes;
            let Some(BoardMsg::Scan { pads, .. }) = dec.next(&mut input) else {
                panic!("{filter:?}: the scan did not decode");
            };
            assert!(chain.process(&pads, &mut out, &mut changes));
            contacts += usize::from(out[1].contact) + usize::from(out[1].n_lines > 0);
        }
        COUNTING.with(|c| c.set(false));
        let after = ALLOCATIONS.load(Ordering::SeqCst);
        assert_eq!(after, before, "{filter:?}: allocations during a scan");
        assert_eq!(contacts, 4, "{filter:?}: the scans had content");
    }
}
