//! The mapper's collision check on the shipped model: the zero pose is free,
//! the palm driven into the table or beside an object is reported by name,
//! a thumb curled into the palm is a link–link collision, fingertips may
//! touch the scene and the other phalanges may not, the margin counts, and
//! scenes load from their description with errors that name the item.

mod common;

use common::robot;
use kinematics::collision::{
    CheckerOptions, Collision, CollisionError, Obstacle, SceneDesc, TABLE_THICKNESS_M,
};
use kinematics::{CollisionChecker, Robot, Scene};
use nalgebra::{Isometry3, Point3, Vector3};

fn checker(options: &CheckerOptions) -> CollisionChecker {
    match CollisionChecker::new(robot(), options) {
        Ok(c) => c,
        Err(e) => panic!("{e}"),
    }
}

fn zero() -> Vec<f64> {
    vec![0.0; robot().dof()]
}

fn link(name: &str) -> usize {
    match robot().link_index(name) {
        Some(l) => l,
        None => panic!("no link {name}"),
    }
}

/// The pose of `link` at `q`.
fn pose(q: &[f64], name: &str) -> Isometry3<f64> {
    *robot().forward(q).link(link(name))
}

fn names(robot: &Robot, scene: &Scene, all: &[Collision]) -> Vec<String> {
    all.iter().map(|c| c.describe(robot, scene)).collect()
}

#[test]
fn the_zero_pose_is_free_of_collisions_with_and_without_a_table() {
    let mut c = checker(&CheckerOptions::default());
    assert!(c.checked_pairs() > 50, "{} pairs", c.checked_pairs());
    assert_eq!(c.check(robot(), &zero(), &Scene::new()), None);
    let mut scene = Scene::new();
    scene.add_table(0.10, [0.55, 0.0], [0.9, 1.2]);
    assert_eq!(c.check(robot(), &zero(), &scene), None);
}

#[test]
fn the_palm_driven_into_the_table_is_reported_as_palm_table() {
    let mut c = checker(&CheckerOptions::default());
    let q = zero();
    // The arm stands straight up with the fingers up: a table slab whose
    // top is 90 mm above the flange holds the palm (0..100 mm along it).
    let palm = pose(&q, "palm");
    let mut scene = Scene::new();
    let top = palm.translation.z + 0.09;
    scene.add_table(top, [palm.translation.x, palm.translation.y], [0.4, 0.4]);
    let mut all = Vec::new();
    c.check_all(robot(), &q, &scene, &mut all);
    let found = names(robot(), &scene, &all);
    assert!(found.iter().any(|n| n == "palm–table"), "{found:?}");
    let first = c.check(robot(), &q, &scene);
    assert!(
        first.is_some_and(|f| f.with == Obstacle::Scene(0)),
        "{first:?}"
    );
    // Under the shoulder, the same table is clear of everything.
    let mut below = Scene::new();
    let top = 0.3;
    assert!(top + TABLE_THICKNESS_M < 0.6718 - 0.1);
    below.add_table(top, [palm.translation.x, palm.translation.y], [0.4, 0.4]);
    assert_eq!(c.check(robot(), &q, &below), None);
}

/// A 24 mm box beside the palm's +y face, `gap` (m) from it, near the
/// palm's end (clear of the fingers above and the wrist below).
fn box_beside_palm(q: &[f64], gap: f64) -> Scene {
    let palm = pose(q, "palm");
    let centre = palm * Point3::new(0.0, 0.015 + gap + 0.012, 0.075);
    let mut scene = Scene::new();
    scene.add_box(
        "block",
        Vector3::new(0.012, 0.012, 0.012),
        Isometry3::from_parts(centre.coords.into(), palm.rotation),
    );
    scene
}

#[test]
fn an_object_against_the_palm_collides_and_the_margin_counts() {
    let q = zero();
    let mut c = checker(&CheckerOptions::default());
    let touching = box_beside_palm(&q, -0.001);
    let hit = c.check(robot(), &q, &touching);
    let described = hit.map(|h| h.describe(robot(), &touching));
    assert_eq!(described.as_deref(), Some("palm–block"), "{hit:?}");
    assert!(hit.is_some_and(|h| h.distance_m < 0.0), "{hit:?}");
    // 1 mm away: inside the default 2 mm margin, outside a 0.5 mm one.
    let near = box_beside_palm(&q, 0.001);
    assert!(c.check(robot(), &q, &near).is_some());
    let mut tight = checker(&CheckerOptions {
        margin_m: 0.0005,
        ..CheckerOptions::default()
    });
    assert_eq!(tight.check(robot(), &q, &near), None);
}

/// A small box around a point of `link` (its frame origin moved `along` m
/// along its z) at `q`.
fn box_at(q: &[f64], name: &str, along: f64) -> Scene {
    let p = pose(q, name) * Point3::new(0.0, 0.0, along);
    let mut scene = Scene::new();
    scene.add_box(
        "post",
        Vector3::new(0.004, 0.004, 0.004),
        Isometry3::translation(p.x, p.y, p.z),
    );
    scene
}

#[test]
fn fingertips_may_touch_the_scene_and_the_other_phalanges_may_not() {
    let q = zero();
    let mut c = checker(&CheckerOptions::default());
    for f in 0..4 {
        let distal = format!("f{f}_distal");
        assert!(!c.checks_scene(link(&distal)), "{distal}");
        assert!(c.checks_scene(link(&format!("f{f}_middle"))));
        let tip = box_at(&q, &distal, 0.0125);
        assert_eq!(c.check(robot(), &q, &tip), None, "{distal}");
    }
    assert!(c.checks_scene(link("palm")) && c.checks_scene(link("puma_link3")));
    // The fixed base never moves, so it is not checked against anything.
    assert!(!c.checks_scene(link("base_link")));
    let middle = box_at(&q, "f1_middle", 0.015);
    let hit = c
        .check(robot(), &q, &middle)
        .map(|h| h.describe(robot(), &middle));
    assert_eq!(hit.as_deref(), Some("f1_middle–post"));
    // Configured otherwise, the middle phalanx may touch too.
    let names: Vec<String> = (0..4)
        .flat_map(|f| [format!("f{f}_distal"), format!("f{f}_middle")])
        .collect();
    let mut lax = checker(&CheckerOptions {
        scene_contact_links: Some(names),
        ..CheckerOptions::default()
    });
    assert_eq!(lax.check(robot(), &q, &middle), None);
}

/// The thumb's joints set to (MCP, PIP, DIP) degrees, the rest at zero.
fn thumb_curled(mcp: f64, pip: f64, dip: f64) -> Vec<f64> {
    let mut q = zero();
    q[Robot::finger_joint(0, 1)] = mcp.to_radians();
    q[Robot::finger_joint(0, 2)] = pip.to_radians();
    q[Robot::finger_joint(0, 3)] = dip.to_radians();
    q
}

#[test]
fn a_thumb_curled_into_the_palm_is_a_link_link_collision_unless_allowed() {
    let mut c = checker(&CheckerOptions::default());
    let q = thumb_curled(90.0, 100.0, 80.0);
    assert!(robot().within_limits(&q));
    let hit = c.check(robot(), &q, &Scene::new());
    let Some(Collision {
        link: a,
        with: Obstacle::Link(b),
        ..
    }) = hit
    else {
        panic!("no link-link collision: {hit:?}");
    };
    let (na, nb) = (robot().link_name(a), robot().link_name(b));
    assert!(na.starts_with("f0_") || nb.starts_with("f0_"), "{na}–{nb}");
    // Allowing exactly the pairs it reports clears it, pair by pair.
    let mut allowed = Vec::new();
    let mut all = Vec::new();
    for _ in 0..20 {
        let mut lax = checker(&CheckerOptions {
            allowed_pairs: allowed.clone(),
            ..CheckerOptions::default()
        });
        lax.check_all(robot(), &q, &Scene::new(), &mut all);
        let Some(first) = all.first() else { break };
        let Obstacle::Link(other) = first.with else {
            panic!("{first:?}")
        };
        allowed.push((
            robot().link_name(first.link).to_string(),
            robot().link_name(other).to_string(),
        ));
    }
    assert!(all.is_empty(), "{all:?}");
    assert!(!allowed.is_empty());
}

#[test]
fn adjacent_links_and_pairs_touching_at_the_zero_pose_are_allowed() {
    let c = checker(&CheckerOptions::default());
    assert!(!c.checks_pair(link("palm"), link("f1_base")));
    assert!(!c.checks_pair(link("f1_proximal"), link("f1_middle")));
    assert!(!c.checks_pair(link("puma_link6"), link("palm")));
    assert!(c.checks_pair(link("f0_distal"), link("f1_distal")));
    assert!(c.checks_pair(link("palm"), link("f0_middle")));
}

#[test]
fn a_scene_description_loads_from_toml_and_bad_values_name_the_item() {
    let text = r#"
        [table]
        top_height = 0.10
        size = [0.9, 1.2]
        centre = [0.55, 0.0]
        [[objects]]
        kind = "block"
        name = "block"
        size = [0.04, 0.04, 0.04]
        position = [0.5, 0.1, 0.10]
        yaw_deg = 30
        [[objects]]
        kind = "cylinder"
        name = "can"
        radius = 0.02
        height = 0.1
        position = [0.5, -0.1, 0.10]
    "#;
    let desc: SceneDesc = match toml::from_str(text) {
        Ok(d) => d,
        Err(e) => panic!("{e}"),
    };
    let scene = match Scene::from_desc(&desc) {
        Ok(s) => s,
        Err(e) => panic!("{e}"),
    };
    assert_eq!(scene.len(), 3);
    assert_eq!(
        (0..3).map(|i| scene.name(i)).collect::<Vec<_>>(),
        ["table", "block", "can"]
    );
    // Read from TOML, a bad value is refused where it stands, saying what
    // was expected; a key the kind lacks or does not take, by name.
    for (from, to, want) in [
        (
            "radius = 0.02",
            "radius = -0.02",
            "a length in metres above 0",
        ),
        (
            "size = [0.9, 1.2]",
            "size = [0.9, nan]",
            "[x, y] in metres, each above 0",
        ),
        ("yaw_deg = 30", "yaw = 30", "unknown field `yaw`"),
        (
            "kind = \"cylinder\"",
            "kind = \"cone\"",
            "unknown variant `cone`",
        ),
        (
            "radius = 0.02",
            "size = [0.02, 0.02, 0.1]",
            "a cylinder takes `radius` and `height`, not `size`",
        ),
        (
            "size = [0.04, 0.04, 0.04]",
            "radius = 0.02",
            "a block needs `size`",
        ),
    ] {
        let bad = text.replace(from, to);
        let err = toml::from_str::<SceneDesc>(&bad)
            .err()
            .map(|e| e.to_string());
        assert!(
            err.as_ref().is_some_and(|e| e.contains(want)),
            "{to}: {err:?}"
        );
    }
    // Built in code, the same checks hold when the scene is made.
    let mut desc: SceneDesc = match toml::from_str(text) {
        Ok(d) => d,
        Err(e) => panic!("{e}"),
    };
    if let Some(kinematics::collision::ObjectDesc::Cylinder { radius, .. }) =
        desc.objects.get_mut(1)
    {
        *radius = -0.02;
    }
    let err = Scene::from_desc(&desc).err();
    assert!(
        matches!(&err, Some(CollisionError::BadScene { item, key: "radius", .. }) if item == "object \"can\""),
        "{err:?}"
    );
    // Names: unique, and not the table's.
    let twice = text.replace("name = \"can\"", "name = \"block\"");
    let desc: SceneDesc = match toml::from_str(&twice) {
        Ok(d) => d,
        Err(e) => panic!("{e}"),
    };
    let err = Scene::from_desc(&desc).err();
    assert!(
        matches!(&err, Some(CollisionError::BadName { index: 1, message }) if message.contains("object #0 already has the name \"block\"")),
        "{err:?}"
    );
    let table = text.replace("name = \"can\"", "name = \"table\"");
    let desc: SceneDesc = match toml::from_str(&table) {
        Ok(d) => d,
        Err(e) => panic!("{e}"),
    };
    assert!(matches!(
        desc.check_names(),
        Err(CollisionError::BadName { index: 1, .. })
    ));
}

#[test]
fn options_naming_links_the_model_lacks_are_refused() {
    let err = CollisionChecker::new(
        robot(),
        &CheckerOptions {
            scene_contact_links: Some(vec!["f9_distal".into()]),
            ..CheckerOptions::default()
        },
    )
    .err();
    assert_eq!(
        err,
        Some(CollisionError::UnknownLink {
            option: "scene_contact_links",
            link: "f9_distal".into()
        })
    );
    let short = CollisionChecker::new(
        robot(),
        &CheckerOptions {
            reference_poses: vec![vec![0.0; 3]],
            ..CheckerOptions::default()
        },
    )
    .err();
    assert!(matches!(
        short,
        Some(CollisionError::BadPose { found: 3, .. })
    ));
}
