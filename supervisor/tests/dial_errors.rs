//! Every load-time error that docs/dial.md names, each found before anything
//! moves, with file:line:col, what was expected and what was found.

#![allow(clippy::unwrap_used)] // test helpers too: a failed unwrap is a failed test with a location

mod dial_common;

use dial_common::{errors, load, load_in};
use supervisor::dial::ErrorKind;

/// The single error of `text`: (kind, line, col, message).
fn one(text: &str) -> (ErrorKind, usize, usize, String) {
    let d = errors(text);
    assert_eq!(d.0.len(), 1, "expected one error:\n{}", d.render());
    let e = &d.0[0];
    (e.kind, e.line(), e.col(), e.message.clone())
}

#[test]
fn unterminated_comment_is_an_error_at_its_opening() {
    let (k, l, c, _) = one("% a wait\na #\n  /* no end\n");
    assert_eq!((k, l, c), (ErrorKind::UnterminatedComment, 3, 3));
}

#[test]
fn a_tab_in_an_execution_line_is_an_error() {
    let (k, l, c, m) = one("% a wait\na  #=\t#\n");
    assert_eq!((k, l, c), (ErrorKind::TabInExecutionLine, 2, 6));
    assert!(m.contains("found a tab"), "{m}");
}

#[test]
fn defining_an_event_twice_names_both_lines() {
    let d = errors("% a wait\n\n% a limp 0x0001\n");
    let e = d.find(ErrorKind::DuplicateEvent).unwrap();
    assert_eq!((e.line(), e.col()), (3, 3));
    assert!(
        e.message.contains("already defined on line 1"),
        "{}",
        e.message
    );
    let r = e.render();
    assert!(r.contains("first defined here, on line 1"), "{r}");
    assert!(r.contains("defined again here, on line 3"), "{r}");
}

#[test]
fn unknown_instruction() {
    let (k, l, c, m) = one("% a fly_to 1 2\n");
    assert_eq!((k, l, c), (ErrorKind::UnknownInstruction, 1, 5));
    assert_eq!(m, "expected an instruction, found `fly_to`");
}

#[test]
fn wrong_arity_shows_the_signature() {
    let d = errors("% a move_finger 1 0 2000\n");
    let e = &d.0[0];
    assert_eq!(e.kind, ErrorKind::WrongArity);
    assert_eq!(e.message, "expected 5 arguments for `move_finger`, found 3");
    assert_eq!(
        e.help.as_deref(),
        Some("the signature is `move_finger F j0 j1 j2 j3`")
    );
    let (k, ..) = one("% t puma_mut_force 0x0666\n");
    assert_eq!(k, ErrorKind::WrongArity);
    let (k, _, _, m) = one("% w wait 3\n");
    assert_eq!(
        (k, m.as_str()),
        (
            ErrorKind::WrongArity,
            "expected 0 arguments for `wait`, found 1"
        )
    );
    assert!(load("% t puma_mut_force\n% u puma_mut_tact 4\n").is_ok());
}

#[test]
fn wrong_argument_types_and_ranges() {
    for (text, kind, col, found) in [
        (
            "% a move_finger \"1\" 0 0 0 0\n",
            ErrorKind::WrongArgType,
            17,
            "the string \"1\"",
        ),
        (
            "% a move_finger 1.5 0 0 0 0\n",
            ErrorKind::WrongArgType,
            17,
            "the number 1.5",
        ),
        (
            "% a move_finger 4 0 0 0 0\n",
            ErrorKind::ArgOutOfRange,
            17,
            "the integer 4",
        ),
        (
            "% a hand_pose open_hand\n",
            ErrorKind::WrongArgType,
            15,
            "`open_hand`",
        ),
        (
            "% a grasp_force 0x10000 1 2\n",
            ErrorKind::ArgOutOfRange,
            17,
            "the integer 65536",
        ),
        (
            "% a grasp_force 1 1 -2\n",
            ErrorKind::ArgOutOfRange,
            21,
            "the integer -2",
        ),
        (
            "% a limp 0.5\n",
            ErrorKind::WrongArgType,
            10,
            "the number 0.5",
        ),
    ] {
        let (k, l, c, m) = one(text);
        assert_eq!((k, l, c), (kind, 1, col), "{text}: {m}");
        assert!(m.starts_with("expected "), "{m}");
        assert!(m.ends_with(&format!("found {found}")), "{text}: {m}");
    }
}

#[test]
fn bad_literals() {
    let (k, _, c, m) = one("% a hand_pose \"open\\n\"\n");
    assert_eq!((k, c), (ErrorKind::BadLiteral, 20));
    assert!(m.contains("`\\n`"), "{m}");
    let (k, ..) = one("% a hand_pose \"open\n");
    assert_eq!(k, ErrorKind::BadLiteral);
}

#[test]
fn undefined_poses_locations_and_programs_are_rejected_at_load_time() {
    let (k, _, c, m) = one("% a hand_pose \"claw\"\n");
    assert_eq!((k, c), (ErrorKind::UnknownPose, 15));
    assert_eq!(m, "expected a known pose, found `claw`");
    let (k, _, _, m) = one("% a move_arm \"moon\"\n");
    assert_eq!(
        (k, m.as_str()),
        (
            ErrorKind::UnknownLocation,
            "expected a known location, found `moon`"
        )
    );
    let (k, _, _, m) = one("% a puma_command \"ex fly_away\"\n");
    assert_eq!(
        (k, m.as_str()),
        (
            ErrorKind::UnknownProgram,
            "expected a known program, found `fly_away`"
        )
    );
    let (k, ..) = one("% a puma_command \"DO MOVE moon\"\n");
    assert_eq!(k, ErrorKind::UnknownLocation);
    let (k, ..) = one("% a puma_command \"launch\"\n");
    assert_eq!(k, ErrorKind::UnknownMonitorCommand);
    assert!(load("% a puma_command \"EX Relocate_Object\"\n% b move_arm \"FINAL_ARM_POS\"\n% c puma_command \"speed 30\"\n").is_ok());
    // A pose stored by the script itself is known.
    assert!(load("% s save_pose \"mine\"\n% h hand_pose \"mine\"\ns #\nh  #\n").is_ok());
}

#[test]
fn execution_lines_name_defined_events() {
    let (k, l, c, m) = one("% a wait\na #\nb  #\n");
    assert_eq!((k, l, c), (ErrorKind::UndefinedEvent, 3, 1));
    assert_eq!(m, "expected a defined event in column 1, found `b`");
}

#[test]
fn time_field_errors_have_line_and_column() {
    for (text, col, m) in [
        ("% a wait\na #= =\n", 6, "expected `#` before `=`"),
        ("% a wait\na #=x\n", 5, "found `x`"),
        // A mark left of the block's origin can only be a `=` with nothing to continue.
        (
            "% a wait\n% b wait\na    #==\nb   =#\n",
            5,
            "expected `#` before `=`",
        ),
    ] {
        let (k, l, c, msg) = one(text);
        assert_eq!(k, ErrorKind::BadTimeField, "{text}");
        assert_eq!((c, l > 1), (col, true), "{text}: {msg}");
        assert!(msg.contains(m), "{text}: {msg}");
    }
}

#[test]
fn resource_conflicts_name_both_events_and_their_ticks() {
    let text = "% c move_finger 1 0 0 0 0\n% p hand_pose \"open_hand\"\n% l limp 0x0200\n\
                % g guarded_tact 2 0 0 0 0\n% s save_pose \"x\"\n\
                c #====\np     #==\nl #=\ng  #\ns #====\n";
    let d = errors(text);
    let got: Vec<&str> = d.0.iter().map(|e| e.message.as_str()).collect();
    assert_eq!(
        got,
        vec![
            "expected one event at a time on the finger 1, found `p` (ticks 5-7) \
             overlapping `c` (ticks 1-5) in ticks 5-5",
            "expected one event at a time on the joints 0x0200, found `g` (ticks 2-2) \
             overlapping `l` (ticks 1-2) in ticks 2-2",
        ]
    );
    assert!(d.0.iter().all(|e| e.kind == ErrorKind::ResourceConflict));
    let r = d.0[0].render();
    assert!(
        r.contains("`c` drives the finger 1") && r.contains("`p` drives the hand"),
        "{r}"
    );
    // The arm: two arm events in one tick; and the same events one after the other are fine.
    let (k, ..) = one("% a move_arm \"final_arm_pos\"\n% b puma_mut_tact\na #=\nb  #\n");
    assert_eq!(k, ErrorKind::ResourceConflict);
    assert!(load("% a move_arm \"final_arm_pos\"\n% b puma_mut_tact\na #=\nb   #\n").is_ok());
}

#[test]
fn directive_errors() {
    let (k, l, c, m) = one("% a wait\n@tick 100\na #\n");
    assert_eq!((k, l, c), (ErrorKind::BadDirective, 2, 10));
    assert!(m.contains("`ms` or `s`"), "{m}");
    let (k, l, ..) = one("% a wait\n@repeat 3\n@tick 5ms\na #\n");
    assert_eq!((k, l), (ErrorKind::RepeatWithoutBlock, 2));
    let (k, ..) = one("% a wait\na #\n@repeat until reached(a)\n");
    assert_eq!(k, ErrorKind::RepeatWithoutBlock);
    let (k, l, c, _) = one("% a wait\n@repeat until contact(b)\na #\n");
    assert_eq!((k, l, c), (ErrorKind::UndefinedEvent, 2, 23));
    let (k, ..) = one("% a wait\n@repeat until temperature > 3\na #\n");
    assert_eq!(k, ErrorKind::UnknownSensor);
    let (k, _, _, m) = one("% a wait\n@repeat until joint(1) > 3\na #\n");
    assert_eq!(k, ErrorKind::BadPredicate);
    assert_eq!(m, "expected `,`, found `)`");
    // Comments and definitions may stand between @repeat and its block.
    assert!(load("@repeat 2\n/* ruler */\n% a wait\na #\n").is_ok());
}

#[test]
fn run_and_if_load_their_scripts_and_report_their_errors() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("sub.dial"), "% x wait\nx #\ny #\n").unwrap();
    std::fs::write(dir.path().join("ok.dial"), "% x wait\nx #=\n").unwrap();
    let d = load_in("@run \"sub.dial\"\n", dir.path()).unwrap_err();
    assert_eq!(d.0.len(), 1);
    assert_eq!(d.0[0].kind, ErrorKind::UndefinedEvent);
    assert!(d.0[0].to_string().contains("sub.dial:3:1"), "{}", d.0[0]);
    let d = load_in(
        "@if object_held == 1 run \"ok.dial\" else run \"gone.dial\"\n",
        dir.path(),
    )
    .unwrap_err();
    assert_eq!(d.0[0].kind, ErrorKind::MissingScript);
    assert_eq!((d.0[0].line(), d.0[0].col()), (1, 45));
    assert!(
        load_in(
            "@if object_held == 1 run \"ok.dial\" else run \"ok.dial\"\n",
            dir.path()
        )
        .is_ok()
    );
}

#[test]
fn recursion_deeper_than_16_is_rejected() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(
        dir.path().join("self.dial"),
        "% x wait\nx #\n@run \"self.dial\"\n",
    )
    .unwrap();
    let d = load_in("@run \"self.dial\"\n", dir.path()).unwrap_err();
    let e = d.find(ErrorKind::RecursionTooDeep).unwrap();
    assert!(e.message.contains("at most 16 deep"), "{}", e.message);
    assert!(e.message.contains("depth 17"), "{}", e.message);
    // 16 levels are fine.
    for i in 1..16 {
        std::fs::write(
            dir.path().join(format!("l{i}.dial")),
            format!("@run \"l{}.dial\"\n", i + 1),
        )
        .unwrap();
    }
    std::fs::write(dir.path().join("l16.dial"), "% x wait\nx #\n").unwrap();
    assert!(load_in("@run \"l1.dial\"\n", dir.path()).is_ok());
}

#[test]
fn all_errors_of_a_script_are_reported_at_once_in_source_order() {
    let d = errors("% a fly\n% b wait\nb #\nc #\n@nope\n% b wait\n");
    let kinds: Vec<ErrorKind> = d.0.iter().map(|e| e.kind).collect();
    assert_eq!(
        kinds,
        vec![
            ErrorKind::UnknownInstruction,
            ErrorKind::UndefinedEvent,
            ErrorKind::BadDirective,
            ErrorKind::DuplicateEvent,
        ]
    );
}

#[test]
fn a_report_shows_file_line_col_the_source_line_and_a_caret() {
    let d = errors("% curl move_finger 1 0 6000 7000 5000\ncurl #===\nextend #==\n");
    let r = d.render();
    assert!(r.contains("test.dial:3:1"), "{r}");
    assert!(r.contains("3 | extend #=="), "{r}");
    assert!(r.contains("^^^"), "{r}");
    assert!(
        r.contains("expected a defined event in column 1, found `extend`"),
        "{r}"
    );
    assert!(r.contains("dial::undefined_event"), "{r}");
}
