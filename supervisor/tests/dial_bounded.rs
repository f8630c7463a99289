//! The checker stays bounded for any input: a conflict is reported once per
//! event occurrence, at most `MAX_DIAGNOSTICS` diagnostics are kept ("… and
//! N more"), and memory and time grow linearly with the script.

#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test with a location

mod dial_common;

use std::time::{Duration, Instant};

use dial_common::errors;
use proptest::prelude::*;
use supervisor::dial::ErrorKind;
use supervisor::dial::diag::MAX_DIAGNOSTICS;

/// `n` events on finger 1, all in tick 1 of one block.
fn pile_up(n: usize) -> String {
    let mut s = String::new();
    for i in 0..n {
        s.push_str(&format!("% e{i:05} move_finger 1 0 0 0 0\n"));
    }
    // Names of one width: every mark in the same column, tick 1.
    for i in 0..n {
        s.push_str(&format!("e{i:05} #\n"));
    }
    s
}

#[test]
fn ten_thousand_events_on_one_resource_report_each_conflict_once_and_stop() {
    let text = pile_up(10_000);
    let start = Instant::now();
    let d = errors(&text);
    let took = start.elapsed();
    // Each of the 9,999 later events conflicts; each is counted once.
    assert_eq!(d.total(), 9_999);
    assert_eq!(d.0.len(), MAX_DIAGNOSTICS);
    assert!(d.0.iter().all(|e| e.kind == ErrorKind::ResourceConflict));
    let out = d.render();
    assert!(
        out.contains(&format!(
            "... and {} more errors (only the first {MAX_DIAGNOSTICS} are shown)",
            9_999 - MAX_DIAGNOSTICS
        )),
        "{}",
        &out[out.len().saturating_sub(300)..]
    );
    assert!(out.len() < 100_000, "{} bytes of output", out.len());
    assert!(took < Duration::from_secs(10), "took {took:?}");
    // The first ones in source order are the ones shown.
    assert_eq!(d.0[0].line(), 10_002);
}

fn script(events: Vec<(u8, u8, u8)>) -> String {
    // (finger 0..4, start column 0..40, length 1..8)
    let mut s = String::new();
    for (i, (f, _, _)) in events.iter().enumerate() {
        s.push_str(&format!("% e{i} move_finger {} 0 0 0 0\n", f % 4));
    }
    for (i, (_, col, len)) in events.iter().enumerate() {
        s.push_str(&format!(
            "e{i} {}#{}\n",
            " ".repeat(usize::from(*col % 40)),
            "=".repeat(usize::from(*len % 8))
        ));
    }
    s
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

    /// Any block of up to 3,000 events on 4 fingers: at most one conflict
    /// per occurrence, at most MAX_DIAGNOSTICS reported, output bounded.
    #[test]
    fn diagnostics_are_bounded_for_any_block(
        events in proptest::collection::vec((0u8..4, 0u8..40, 1u8..8), 1..3000)
    ) {
        let n = events.len();
        let text = script(events);
        let start = Instant::now();
        if let Err(d) = dial_common::load(&text) {
            prop_assert!(d.0.len() <= MAX_DIAGNOSTICS);
            prop_assert!(d.total() < n, "{} conflicts for {n} occurrences", d.total());
            prop_assert!(d.0.iter().all(|e| e.kind == ErrorKind::ResourceConflict));
            prop_assert!(d.render().len() < 100_000);
        }
        prop_assert!(start.elapsed() < Duration::from_secs(5));
    }
}
