//! Property tests of the DIAL front end: no input makes the loader panic,
//! and for random well-formed blocks the schedule is exactly what the marks
//! say (tick 1 at the leftmost `#`, one occurrence per `#`, its `=` after).

#![allow(clippy::unwrap_used)] // test helpers too: a failed unwrap is a failed test with a location

mod dial_common;

use std::path::Path;

use proptest::prelude::*;
use supervisor::dial::schedule::Schedule;
use supervisor::dial::{Library, load_str};

fn lib() -> Library {
    let mut lib = Library::default();
    lib.poses.insert("open_hand".into());
    lib.add_val2(".PROGRAM p()\n.END\nhome 1 2 3 4 5 6\n")
        .expect("the test's VAL-II text is valid");
    lib
}

/// Text made mostly of DIAL's own characters, so that the random inputs
/// reach deep into the parser rather than failing on the first byte.
fn dialish() -> impl Strategy<Value = String> {
    let piece = prop_oneof![
        Just("#".to_string()),
        Just("=".to_string()),
        Just(" ".to_string()),
        Just("\n".to_string()),
        Just("\r\n".to_string()),
        Just("\t".to_string()),
        Just("/*".to_string()),
        Just("*/".to_string()),
        Just("%".to_string()),
        Just("@".to_string()),
        Just("\"".to_string()),
        Just("\\".to_string()),
        Just("% a move_finger 1 0 10 20 30\n".to_string()),
        Just("% b hand_pose \"open_hand\"\n".to_string()),
        Just("% c puma_command \"ex p\"\n".to_string()),
        Just("@repeat until contact(a) or joint(1,2) > -3 max 2\n".to_string()),
        Just("@repeat 2\n".to_string()),
        Just("@tick 10ms\n".to_string()),
        Just("@if not reached(b) run \"x.dial\"\n".to_string()),
        Just("a ".to_string()),
        Just("b ".to_string()),
        Just("0x".to_string()),
        Just("-".to_string()),
        Just("é".to_string()),
        "[ -~]{1,6}".prop_map(|s| s),
        any::<char>().prop_map(|c| c.to_string()),
    ];
    proptest::collection::vec(piece, 0..60).prop_map(|v| v.concat())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 2000, ..ProptestConfig::default() })]

    #[test]
    fn the_loader_never_panics_on_dial_like_text(text in dialish()) {
        let lib = lib();
        if let Err(d) = load_str("p.dial", &text, Path::new("/nonexistent"), &lib) {
            // Rendering must not panic either, and every error points into its file.
            let _ = d.render();
            for e in &d.0 {
                prop_assert!(e.span.start <= e.source.text.len());
                prop_assert!(e.line() >= 1 && e.col() >= 1);
            }
        }
    }

    #[test]
    fn the_loader_never_panics_on_any_text(text in any::<String>()) {
        let _ = load_str("p.dial", &text, Path::new("/nonexistent"), &lib()).map_err(|d| d.render());
    }

    #[test]
    fn a_block_schedules_as_its_marks_say(
        lines in proptest::collection::vec(
            (0usize..4, proptest::collection::vec((0usize..3, 1u32..5), 1..4)),
            1..5,
        ),
        indent in 0usize..3,
    ) {
        // Line i drives finger i: no conflicts. Each occurrence: `gap` blanks, then `#`, `len-1` `=`.
        let mut text = String::new();
        for i in 0..lines.len() {
            text.push_str(&format!("% e{i} move_finger {i} 0 0 0 0\n"));
        }
        let mut expected = Vec::new();
        let mut min_col = usize::MAX;
        let mut cols = Vec::new();
        for (i, (lead, occs)) in lines.iter().enumerate() {
            let mut line = format!("e{i} {}", " ".repeat(indent + lead));
            for (gap, len) in occs {
                line.push_str(&" ".repeat(*gap));
                let col = line.chars().count() + 1;
                min_col = min_col.min(col);
                cols.push((i, col, *len));
                line.push('#');
                line.push_str(&"=".repeat(*len as usize - 1));
                // Occurrences on a line are separate only with a blank between them.
                line.push(' ');
            }
            text.push_str(&line);
            text.push('\n');
        }
        for (i, col, len) in cols {
            let start = (col - min_col + 1) as u64;
            expected.push((format!("e{i}"), start, start + u64::from(len) - 1));
        }
        expected.sort_by_key(|(e, s, _)| (*s, e.clone()));
        let p = load_str("b.dial", &text, Path::new("."), &lib()).map_err(|d| d.render());
        prop_assert!(p.is_ok(), "{}\n{:?}", text, p.err());
        let s = Schedule::of(&p.unwrap());
        let mut got: Vec<(String, u64, u64)> = s.rows.iter().map(|r| (r.event.clone(), r.start, r.end)).collect();
        got.sort_by_key(|(e, s, _)| (*s, e.clone()));
        prop_assert_eq!(got, expected.clone());
        prop_assert_eq!(s.ticks, expected.iter().map(|e| e.2).max().unwrap_or(0));
    }
}
