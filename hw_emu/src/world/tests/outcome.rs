//! The outcome report: every object with its pose and state, serializable
//! for `dexctl world --json`, and a table for people; and putting one object
//! down on another.

use super::{pinch, rig_world, run};

const TWO_BLOCKS: &str = r#"
[table]
top_height = 0.10
size = [1.0, 1.0]
[[object]]
name = "bottom"
kind = "block"
size = [0.06, 0.06, 0.03]
position = [0.5, 0.15]
yaw = 10.0
mass = 0.2
[[object]]
name = "top"
kind = "block"
size = [0.04, 0.04, 0.04]
position = [0.5, 0.0]
mass = 0.1
"#;

#[test]
fn a_block_put_down_on_another_rests_on_it_and_the_outcome_says_so() {
    let mut w = rig_world(TWO_BLOCKS);
    let z = 0.10 + 0.015 + 0.08;
    for k in 0..=20 {
        w.set_joints(&pinch([0.5, 0.0, z], 0.0, 0.08 * k as f64 / 20.0));
        w.step(0.004);
    }
    assert_eq!(w.objects()[1].held_by(), 0b11);
    // Up 50 mm, over the bottom block, down until it sits 1 mm too low.
    for k in 1..=50 {
        let s = k as f64 / 50.0;
        w.set_joints(&pinch([0.5, 0.15 * s, z + 0.05 * s], 0.0, 0.08));
        w.step(0.004);
    }
    for k in 1..=50 {
        let s = k as f64 / 50.0;
        w.set_joints(&pinch([0.5, 0.15, z + 0.05 - 0.031 * s], 0.0, 0.08));
        w.step(0.004);
    }
    w.set_joints(&pinch([0.5, 0.15, z + 0.019], 0.0, 0.0));
    run(&mut w, 20);
    let out = w.outcome();
    let top = out.object("top").cloned();
    let bottom = out.object("bottom").cloned();
    let (Some(top), Some(bottom)) = (top, bottom) else {
        panic!("{out:?}")
    };
    assert_eq!(top.resting_on, "bottom", "{top:?}");
    assert!(!top.on_table && bottom.on_table);
    assert!((top.position_m[2] - 0.13).abs() < 2e-4, "{top:?}");
    assert!((bottom.rpy_deg[2] - 10.0).abs() < 1e-9, "{bottom:?}");
    assert!(top.held_by.is_empty() && !top.in_socket && top.unscrewed_deg == 0.0);
}

#[test]
fn the_outcome_serializes_every_field_and_reads_as_a_table() {
    let mut w = rig_world(TWO_BLOCKS);
    let z = 0.10 + 0.015 + 0.08;
    for k in 0..=20 {
        w.set_joints(&pinch([0.5, 0.0, z], 0.0, 0.08 * k as f64 / 20.0));
        w.step(0.004);
    }
    let out = w.outcome();
    let text = match toml::to_string(&out) {
        Ok(t) => t,
        Err(e) => panic!("{e}"),
    };
    for key in [
        "time_s",
        "name",
        "kind",
        "position_m",
        "rpy_deg",
        "held_by",
        "on_table",
        "resting_on",
        "in_socket",
        "unscrewed_deg",
        "max_tilt_deg",
        "touching",
        "collisions",
        "with",
        "max_depth_mm",
        "size_m",
    ] {
        assert!(text.contains(key), "{key} missing in\n{text}");
    }
    let report = w.report();
    let lines: Vec<&str> = report.lines().collect();
    // The object table, then the robot links that touched something: here
    // the pinching thumb and index distal links, on the top block.
    assert_eq!(lines.len(), 4 + out.collisions.len(), "{report}");
    assert!(
        lines[4..]
            .iter()
            .all(|l| l.starts_with('f') && l.contains(" touched top (")),
        "{report}"
    );
    assert!(!out.collisions.is_empty(), "{report}");
    assert!(
        lines[2].starts_with("bottom") && lines[2].contains("on table"),
        "{report}"
    );
    assert!(
        lines[3].starts_with("top") && lines[3].contains("held 0+1"),
        "{report}"
    );
    assert!(
        lines[3].contains("500.0") && lines[3].contains("100.0"),
        "{report}"
    );
}

#[test]
fn a_lid_dropped_onto_the_pitcher_rides_on_it_and_a_block_off_the_table_lands_on_the_floor() {
    let mut w = rig_world(
        r#"
[table]
top_height = 0.10
size = [1.0, 1.0]
[[object]]
name = "pitcher"
kind = "pitcher"
radius = 0.02
height = 0.09
position = [0.5, 0.0]
mass = 0.3
[object.lid]
name = "lid"
[[object]]
name = "block"
kind = "block"
size = [0.04, 0.04, 0.04]
position = [0.45, 0.45]
mass = 0.1
"#,
    );
    let (p, l, b) = (0, 1, 2);
    // Lid 30 mm above the rim, block 20 mm beyond the table's edge.
    let lid = nalgebra::Isometry3::translation(0.5, 0.0, 0.19 + 0.03);
    w.place_object(l, lid);
    w.place_object(b, nalgebra::Isometry3::translation(0.5, 0.52, 0.12));
    run(&mut w, 100);
    let out = w.outcome();
    assert_eq!(out.objects[l].resting_on, "pitcher", "{:?}", out.objects[l]);
    assert!((out.objects[l].position_m[2] - 0.19).abs() < 2e-4);
    assert_eq!(out.objects[b].resting_on, "floor", "{:?}", out.objects[b]);
    assert!(!out.objects[b].on_table && out.objects[b].position_m[2].abs() < 1e-9);
    // Carry the pitcher: the lid comes along.
    let z = 0.13 + 0.065;
    for k in 0..=20 {
        w.set_joints(&pinch([0.5, 0.0, z], 0.0, 0.08 * k as f64 / 20.0));
        w.step(0.004);
    }
    assert_eq!(w.objects()[p].held_by(), 0b11);
    for k in 1..=25 {
        w.set_joints(&pinch(
            [0.5, 0.002 * k as f64, z + 0.002 * k as f64],
            0.0,
            0.08,
        ));
        w.step(0.004);
    }
    let lid_now = w.objects()[l].pose.translation.vector;
    assert!(
        (lid_now - nalgebra::Vector3::new(0.5, 0.05, 0.24)).norm() < 1e-6,
        "{lid_now}"
    );
}
