//! The object catalogue: it loads, every target fits the hand, and bad entries name the file,
//! the entry and the field.

use astra_scenarios::Catalogue;
use astra_scenarios::catalogue::{Difficulty, GraspKind, MAX_GRASP_WIDTH, Size};

#[test]
fn the_builtin_catalogue_loads_and_every_target_fits_the_hand_at_regular_size() {
    let c = Catalogue::builtin();
    assert!(c.objects.len() >= 12 && c.containers.len() >= 5);
    for o in &c.objects {
        let w = o.grasp_width(Size::Regular);
        match o.grasp {
            GraspKind::None => assert!(w.is_none()),
            _ => {
                let w = w.unwrap();
                assert!(w > 0.0 && w <= MAX_GRASP_WIDTH, "{}: {w}", o.name);
            }
        }
        // Every size builds, and sizes scale the grasp width.
        if let (Some(s), Some(r)) = (o.grasp_width(Size::Small), o.grasp_width(Size::Regular)) {
            assert!((s / r - 0.75).abs() < 1e-3, "{}", o.name);
        }
    }
    // The banana lies along x: grasped across it, 36 mm.
    let banana = c.object("banana").unwrap();
    assert!((banana.grasp_width(Size::Regular).unwrap() - 0.036).abs() < 1e-6);
    assert_eq!(
        c.object("apple").unwrap().difficulty_at(Size::Small),
        Difficulty::Medium
    );
    assert_eq!(
        c.object("apple").unwrap().difficulty_at(Size::Large),
        Difficulty::Hard
    );
    // A container stands on the table: its underside at z = 0.
    let bin = c
        .container("bin")
        .unwrap()
        .body("b", "blue", [0.5, 0.0, 0.0], 0.3)
        .unwrap();
    let aabb = bin
        .shape
        .compute_aabb(&astra_robots::geometry::to_parry_pose(&bin.pose));
    assert!(aabb.mins.z.abs() < 1e-5);
}

#[test]
fn catalogue_errors_name_the_entry_and_field() {
    let ok = "[[object]]\nname = \"ball\"\nshape = \"sphere\"\nsize = [0.03]\nmass = 0.1\nfriction = 0.8\ncolors = [\"red\"]\ndifficulty = \"easy\"\ngrasp = \"any\"\n";
    assert!(Catalogue::from_toml_str(ok, "c.toml").is_ok());
    for (text, needle) in [
        (ok.replace("[\"red\"]", "[\"mauve\"]"), "object[0] \"ball\": `colors`: unknown colour \"mauve\""),
        (ok.replace("mass = 0.1", "mass = -1.0"), "`mass` = -1: must be positive"),
        (ok.replace("\"easy\"", "\"trivial\""), "`difficulty` must be easy, medium or hard"),
        (ok.replace("size = [0.03]", "size = [0.03, 0.1]"), "`size`: a sphere needs 1 value(s)"),
        (ok.replace("grasp = \"any\"", "grasp = \"any\"\nweight = 3"), "unknown field `weight`"),
        (format!("{ok}{ok}"), "object[1] \"ball\": `name`: \"ball\" is used twice"),
        (ok.replace("name = \"ball\"", "name = \"Big Ball\""), "must be one lower-case word"),
        ("[[container]]\nname = \"tray\"\nshape = \"box\"\nsize = [0.1, 0.1, 0.1]\ncolors = [\"red\"]\n".into(), "container[0] \"tray\": `shape`: a container is a bin, bowl or plate"),
        ("[[thing]]\n".into(), "top level, line 1, column 3: unknown field `thing`"),
    ] {
        let e = Catalogue::from_toml_str(&text, "c.toml").unwrap_err().to_string();
        assert!(e.starts_with("c.toml: "), "{e}");
        assert!(e.contains(needle), "`{e}` lacks `{needle}`");
    }
}
