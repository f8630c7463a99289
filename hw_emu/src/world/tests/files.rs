//! World files: the shipped ones load and fit the arm's reach, and mistakes
//! are reported with the file, the object or section, the key and what was
//! expected.

use crate::world::{ObjectKind, WorldError, WorldSpec};
use std::path::{Path, PathBuf};

fn worlds_dir() -> PathBuf {
    kinematics::project_path("models/worlds")
}

fn load(name: &str) -> WorldSpec {
    let path = worlds_dir().join(name);
    match WorldSpec::from_file(&path) {
        Ok(s) => s,
        Err(e) => panic!("{e}"),
    }
}

#[test]
fn every_shipped_world_loads_with_objects_in_reach_on_the_table() {
    let names = [
        "default.toml",
        "pick_and_place.toml",
        "pitcher.toml",
        "light_bulb.toml",
        "guarded.toml",
        "slide.toml",
        "task_a.toml",
        "task_c.toml",
        "pick_and_place_step.toml",
    ];
    for name in names {
        let spec = load(name);
        assert!(!spec.objects.is_empty(), "{name}");
        for o in &spec.objects {
            let t = o.pose.translation.vector;
            let r = t.x.hypot(t.y);
            assert!(
                (0.4..=0.6).contains(&r),
                "{name}: {} at {r} m from the base axis",
                o.name
            );
            assert!(t.z >= spec.table.top_height - 1e-9, "{name}: {}", o.name);
        }
    }
}

#[test]
fn the_default_world_has_a_block_and_a_cylinder() {
    let spec = load("default.toml");
    assert!(
        spec.objects
            .iter()
            .any(|o| matches!(o.kind, ObjectKind::Block { .. }))
    );
    assert!(
        spec.objects
            .iter()
            .any(|o| matches!(o.kind, ObjectKind::Cylinder { .. }))
    );
}

#[test]
fn the_task_worlds_hold_what_their_tasks_need() {
    let pitcher = load("pitcher.toml");
    let kinds: Vec<_> = pitcher.objects.iter().map(|o| o.kind.name()).collect();
    assert!(
        kinds.contains(&"pitcher") && kinds.contains(&"lid"),
        "{kinds:?}"
    );
    let bulb = load("light_bulb.toml");
    let s = bulb.objects.iter().find_map(|o| o.socket.as_ref());
    assert!(s.is_some_and(|s| s.engaged && s.free_after_deg > 0.0));
}

#[test]
fn the_teleoperation_task_worlds_hold_what_their_tasks_need() {
    let slide = load("slide.toml");
    assert_eq!(slide.contact.table_friction, Some(0.4));
    assert_eq!(slide.objects.len(), 1);
    let c = load("task_c.toml");
    let y: Vec<f64> = c.objects.iter().map(|o| o.pose.translation.y).collect();
    assert_eq!(y, [-0.06, 0.0, 0.06]);
    let a = load("task_a.toml");
    assert_eq!(a.objects.len(), 3);
    let step = load("pick_and_place_step.toml");
    assert!(
        step.objects
            .iter()
            .any(|o| o.name == "step" && o.height() == 0.05)
    );
}

#[test]
fn friction_keys_default_to_no_pushing_as_older_files_meant_and_can_be_set_per_object() {
    let base = "[table]\ntop_height = 0.1\nsize = [1.0, 1.0]\n";
    let object = "[[object]]\nname = \"b\"\nkind = \"block\"\nsize = [0.04, 0.04, 0.04]\n\
                  position = [0.5, 0.0]\nmass = 0.1\n";
    let plain = match WorldSpec::parse(&format!("{base}{object}"), "w.toml") {
        Ok(s) => s,
        Err(e) => panic!("{e}"),
    };
    assert_eq!(plain.contact, crate::world::ContactParams::default());
    assert_eq!(plain.objects[0].table_friction, None);
    let text = format!(
        "{base}[contact]\ntable_friction = 0.3\ntouch_distance = 0.002\n{object}friction = 0.9\n"
    );
    let set = match WorldSpec::parse(&text, "w.toml") {
        Ok(s) => s,
        Err(e) => panic!("{e}"),
    };
    assert_eq!(set.contact.table_friction, Some(0.3));
    assert_eq!(set.contact.touch_distance, 0.002);
    assert_eq!(set.objects[0].table_friction, Some(0.9));
    let bad = parse_err(&format!("{base}{object}friction = -1\n"));
    assert!(bad.contains("friction") && bad.contains("≥ 0"), "{bad}");
}

fn parse_err(text: &str) -> String {
    match WorldSpec::parse(text, "bad.toml") {
        Ok(_) => panic!("accepted:\n{text}"),
        Err(e) => e.to_string(),
    }
}

const TABLE: &str = "[table]\ntop_height = 0.1\nsize = [1.0, 1.0]\n";

#[test]
fn a_wrong_value_names_the_file_the_object_and_the_key() {
    let e = parse_err(&format!(
        "{TABLE}[[object]]\nname = \"cube\"\nkind = \"block\"\nsize = [0.1, 0.1]\nposition = [0.5, 0.0]\nmass = 0.1\n"
    ));
    assert!(
        e.contains("bad.toml") && e.contains("\"cube\"") && e.contains("`size`"),
        "{e}"
    );
    assert!(e.contains("[x, y, z]"), "{e}");
    let e = parse_err(&format!(
        "{TABLE}[[object]]\nname = \"c\"\nkind = \"cylinder\"\nradius = -1\nheight = 0.1\nposition = [0.5, 0]\nmass = 1\n"
    ));
    assert!(e.contains("`radius`") && e.contains("positive"), "{e}");
}

#[test]
fn an_unknown_key_or_kind_is_an_error_that_lists_what_is_allowed() {
    let e = parse_err(&format!(
        "{TABLE}[[object]]\nname = \"b\"\nkind = \"block\"\nsize = [0.1, 0.1, 0.1]\nposition = [0.5, 0.0]\nmass = 0.1\ncolour = \"red\"\n"
    ));
    assert!(
        e.contains("unknown key `colour`") && e.contains("mass"),
        "{e}"
    );
    let e = parse_err(&format!(
        "{TABLE}[[object]]\nname = \"b\"\nkind = \"sphere\"\n"
    ));
    assert!(
        e.contains("block, cylinder, pitcher or bulb") && e.contains("sphere"),
        "{e}"
    );
}

#[test]
fn objects_off_the_table_below_it_or_named_twice_are_refused() {
    let obj = |name: &str, pos: &str| {
        format!(
            "[[object]]\nname = \"{name}\"\nkind = \"block\"\nsize = [0.1, 0.1, 0.1]\nposition = {pos}\nmass = 0.1\n"
        )
    };
    let e = parse_err(&format!("{TABLE}{}", obj("far", "[2.0, 0.0]")));
    assert!(e.contains("over the table"), "{e}");
    let e = parse_err(&format!("{TABLE}{}", obj("low", "[0.5, 0.0, 0.0]")));
    assert!(e.contains("below"), "{e}");
    let e = parse_err(&format!(
        "{TABLE}{}{}",
        obj("a", "[0.5, 0.0]"),
        obj("a", "[0.6, 0.0]")
    ));
    assert!(e.contains("no other object"), "{e}");
}

#[test]
fn syntax_errors_and_missing_files_say_so() {
    let e = parse_err("[table\n");
    assert!(e.contains("bad.toml") && e.contains("TOML"), "{e}");
    let missing = WorldSpec::from_file(Path::new("/nonexistent/world.toml"));
    assert!(matches!(missing, Err(WorldError::Io { .. })));
}

#[test]
fn stacking_puts_an_object_on_the_one_named() {
    let text = format!(
        "{TABLE}[[object]]\nname = \"a\"\nkind = \"block\"\nsize = [0.1, 0.1, 0.05]\nposition = [0.5, 0.0]\nmass = 0.1\n\
         [[object]]\nname = \"b\"\nkind = \"cylinder\"\nradius = 0.02\nheight = 0.1\nposition = [0.5, 0.0]\nmass = 0.1\non = \"a\"\n"
    );
    let spec = match WorldSpec::parse(&text, "stack.toml") {
        Ok(s) => s,
        Err(e) => panic!("{e}"),
    };
    assert!((spec.objects[1].pose.translation.z - 0.15).abs() < 1e-12);
}

#[test]
fn cut_or_garbled_world_files_are_refused_by_message_never_by_panic() {
    let mut refused = 0;
    for name in [
        "default.toml",
        "pitcher.toml",
        "light_bulb.toml",
        "guarded.toml",
    ] {
        let text = match std::fs::read_to_string(worlds_dir().join(name)) {
            Ok(t) => t,
            Err(e) => panic!("{name}: {e}"),
        };
        let lines: Vec<&str> = text.lines().collect();
        for cut in 0..lines.len() {
            let head = lines[..cut].join("\n");
            // Every value on the cut line replaced by something of the wrong kind.
            let garbled = lines
                .iter()
                .enumerate()
                .map(|(i, l)| match (i == cut, l.split_once('=')) {
                    (true, Some((k, _))) => format!("{k}= \"x\""),
                    _ => l.to_string(),
                })
                .collect::<Vec<_>>()
                .join("\n");
            for text in [head, garbled] {
                if let Err(e) = WorldSpec::parse(&text, name) {
                    assert!(e.to_string().starts_with(name), "{e}");
                    refused += 1;
                }
            }
        }
    }
    assert!(refused > 40, "only {refused} variants refused");
}
