//! Scene files: every malformed entry gives an error naming the file, the entry and the field.

use astra_control::{Scene, SceneError};
use astra_robots::Geometry;

const TABLE: &str = "[[obstacle]]\nname = \"table\"\nshape = \"box\"\nsize = [1.4, 1.8, 0.04]\nposition = [0.35, 0.0, -0.02]\n";

fn parse(text: &str) -> Result<Scene, SceneError> {
    Scene::from_toml_str(text, "scene.toml", None)
}

#[test]
fn the_documented_example_parses() {
    let text = format!(
        "{TABLE}rpy = [0.0, 0.0, 0.1]\n[[object]]\nname = \"red_cube\"\nshape = \"box\"\nsize = [0.05, 0.05, 0.05]\n\
         position = [0.5, 0.1, 0.025]\nmass = 0.1\ncolor = \"red\"\n[[object]]\nname = \"can\"\nshape = \"cylinder\"\n\
         size = [0.03, 0.1]\nposition = [0.4, 0.0, 0.05]\nmass = 0.2\ncolor = [0.1, 0.2, 0.3]\nfriction = 1.0\n"
    );
    let scene = parse(&text).unwrap();
    assert_eq!(scene.obstacles.len(), 1);
    assert_eq!(scene.objects.len(), 2);
    let cube = scene.body("red_cube").unwrap();
    assert_eq!(cube.mass, Some(0.1));
    assert_eq!(
        cube.color,
        Some(astra_control::palette_color("red").unwrap())
    );
    assert_eq!(cube.friction, 0.7);
    assert!((cube.pose.translation.vector.y - 0.1).abs() < 1e-15);
    let can = scene.body("can").unwrap();
    assert_eq!(
        can.geometry,
        Geometry::Cylinder {
            radius: 0.03,
            length: 0.1
        }
    );
    assert_eq!(can.color, Some([0.1, 0.2, 0.3]));
    assert!((scene.body("table").unwrap().pose.rotation.angle() - 0.1).abs() < 1e-12);
}

#[test]
fn mesh_bodies_use_the_convex_hull_of_the_file() {
    let dir = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("scene_mesh");
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(
        dir.join("wedge.obj"),
        "v 0 0 0\nv 0.1 0 0\nv 0 0.1 0\nv 0 0 0.1\nv 0.1 0.1 0\n",
    )
    .unwrap();
    let text = "[[obstacle]]\nname = \"wedge\"\nshape = \"mesh\"\npath = \"wedge.obj\"\nscale = [2.0, 1.0, 1.0]\nposition = [0.5, 0, 0]\n";
    std::fs::write(dir.join("s.toml"), text).unwrap();
    let scene = Scene::from_file(dir.join("s.toml")).unwrap();
    assert!(scene.obstacles[0].shape.as_convex_polyhedron().is_some());
}

#[test]
fn errors_name_file_entry_and_field() {
    let obj = "[[object]]\nname = \"cube\"\nshape = \"box\"\nsize = [0.05, 0.05, 0.05]\nposition = [0.5, 0.1, 0.025]\n";
    let cases: Vec<(String, &str)> = vec![
        (TABLE.replace("size = [1.4, 1.8, 0.04]", "size = [1.4, 1.8, 0.04]\ncolour = \"red\""), "obstacle[0] \"table\": unknown field `colour`"),
        (TABLE.replace("\"box\"", "\"cone\""), "obstacle[0] \"table\": `shape`: unknown shape \"cone\""),
        (TABLE.replace("[1.4, 1.8, 0.04]", "[1.4, 1.8]"), "`size`: a box needs 3 value(s)"),
        (TABLE.replace("[1.4, 1.8, 0.04]", "[1.4, -1.8, 0.04]"), "`size`: value 2 = -1.8 must be positive"),
        (TABLE.replace("[1.4, 1.8, 0.04]", "[1.4, nan, 0.04]"), "`size`: value 2 is not finite"),
        (format!("{obj}mass = 0.0\n"), "object[0] \"cube\": `mass` = 0: must be positive"),
        (format!("{obj}mass = -1.0\n"), "`mass` = -1: must be positive"),
        (obj.to_string(), "`mass` is required for an object"),
        (format!("{TABLE}mass = 2.0\n"), "obstacles are fixed"),
        (format!("{obj}mass = 0.1\ncolor = \"mauve\"\n"), "unknown colour \"mauve\""),
        (format!("{TABLE}{TABLE}"), "obstacle[1] \"table\": `name`: \"table\" is used twice"),
        (TABLE.replace("name = \"table\"\n", ""), "obstacle[0]: missing field `name`"),
        ("[[obstacle]]\nname = \"x\"\nshape = \"mesh\"\npath = \"nowhere.stl\"\nposition = [0, 0, 0]\n".into(), "`path`: cannot read"),
        ("[[obstacles]]\nname = \"x\"\n".into(), "top level: unknown field `obstacles`"),
        ("[[obstacle]\nname = \"x\"\n".into(), "line 1, column"),
    ];
    for (text, needle) in cases {
        let err = parse(&text).expect_err(needle);
        let msg = err.to_string();
        assert!(msg.starts_with("scene.toml"), "{msg}");
        assert!(msg.contains(needle), "`{msg}` lacks `{needle}`");
    }
    let missing = Scene::from_file("/no/such/scene.toml").unwrap_err();
    assert!(missing.to_string().contains("/no/such/scene.toml"));
}
