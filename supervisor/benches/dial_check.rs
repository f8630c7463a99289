//! `check` of a generated 10,000-line script (target: under 100 ms): the
//! whole load — lexing, parsing, the instruction table, the library names,
//! resource conflicts — of a script with 400 definitions and 900 blocks.

use std::fmt::Write as _;
use std::path::Path;

use criterion::{Criterion, criterion_group, criterion_main};
use supervisor::dial::{Library, load_str};

/// A script of exactly `lines` lines: definitions first, then blocks of
/// eight execution lines under a ruler comment, separated by blank lines.
pub fn generated(lines: usize) -> String {
    let mut s = String::from("/* generated for the check benchmark */\n");
    let events = 400;
    for i in 0..events {
        let _ = match i % 4 {
            0 => writeln!(
                s,
                "% e{i} move_finger {} 0 {} 2000 1500 /* finger */",
                i % 4,
                i % 90 * 100
            ),
            1 => writeln!(s, "% e{i} guarded_tact {} 0 6000 6000 4000", i % 4),
            2 => writeln!(s, "% e{i} puma_command \"ex relocate_object\""),
            _ => writeln!(s, "% e{i} wait"),
        };
    }
    let mut n = events + 1;
    let mut b = 0;
    while n + 10 <= lines {
        s.push_str("\n/*     123456789012345678901234567890 */\n");
        for k in 0..8 {
            let e = (b * 8 + k) % events;
            // Finger k%4 from tick 1 + 3k for 3 ticks: no two lines of a block share a finger in time.
            let _ = writeln!(s, "e{e:<4} {}#==", " ".repeat(3 * k));
        }
        n += 10;
        b += 1;
    }
    while n < lines {
        s.push_str("/* pad */\n");
        n += 1;
    }
    s
}

fn bench(c: &mut Criterion) {
    let text = generated(10_000);
    assert_eq!(text.lines().count(), 10_000);
    let mut lib = Library::default();
    lib.add_val2(".PROGRAM relocate_object()\n.END\n")
        .expect("the bench's VAL-II text is valid");
    if let Err(d) = load_str("gen.dial", &text, Path::new("."), &lib) {
        panic!("the generated script does not check:\n{}", d.render());
    }
    c.bench_function("check 10k lines", |b| {
        b.iter(|| {
            load_str(
                "gen.dial",
                std::hint::black_box(&text),
                Path::new("."),
                &lib,
            )
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
