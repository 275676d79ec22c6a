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
        (TABLE.replace("\"box\"", "\"hull\"").replace("size = [1.4, 1.8, 0.04]", "points = [[0, 0, 0], [1, 0, 0], [0, 1, 0]]"), "`points`: a hull needs at least 4 points, got 3"),
        (TABLE.replace("\"box\"", "\"hull\"").replace("size = [1.4, 1.8, 0.04]", "points = [[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]]"), "`points`: the points are flat"),
        (TABLE.replace("\"box\"", "\"hull\""), "`size` is not used by hulls"),
        (TABLE.replace("size = [1.4, 1.8, 0.04]", "size = [1.4, 1.8, 0.04]\npoints = [[0, 0, 0]]"), "`points` is only for hulls"),
        (TABLE.replace("size = [1.4, 1.8, 0.04]", "size = [1.4, 1.8, 0.04]\nwall = 0.01"), "`wall` is only for containers"),
        (TABLE.replace("\"box\"", "\"bin\"").replace("size = [1.4, 1.8, 0.04]", "size = [0.3, 0.3, 0.1]\nwall = 0.2"), "`wall` = 0.2: must be positive and less than 0.05"),
        (TABLE.replace("\"box\"", "\"bowl\""), "`size`: a bowl needs 2 value(s) (rim radius, height)"),
        (TABLE.replace("\"box\"", "\"compound\""), "a compound is made of its `part` entries"),
        (TABLE.replace("\"box\"", "\"compound\"").replace("size = [1.4, 1.8, 0.04]\n", ""), "a compound needs at least one"),
        (format!("{TABLE}[[obstacle.part]]\nshape = \"sphere\"\nsize = [0.1]\n"), "`part` entries are only for compounds, not for a box"),
        ("[[obstacle]]\nname = \"c\"\nshape = \"compound\"\nposition = [0, 0, 0]\n[[obstacle.part]]\nshape = \"sphere\"\nsize = [0.1]\n[[obstacle.part]]\nshape = \"box\"\nsize = [0.1]\n".into(), "obstacle[0] \"c\": part[1]: `size`: a box needs 3 value(s)"),
        ("[[obstacle]]\nname = \"c\"\nshape = \"compound\"\nposition = [0, 0, 0]\n[[obstacle.part]]\nshape = \"compound\"\n".into(), "part[0]: parts cannot be compounds"),
        ("[[obstacle]]\nname = \"c\"\nshape = \"compound\"\nposition = [0, 0, 0]\n[[obstacle.part]]\nshape = \"sphere\"\nsize = [0.1]\nposition = [0, inf, 0]\n".into(), "part[0]: `position`: value 2 is not finite"),
        ("[[obstacle]]\nname = \"c\"\nshape = \"compound\"\nposition = [0, 0, 0]\n[[obstacle.part]]\nshape = \"sphere\"\nsize = [0.1]\nmass = 1.0\n".into(), "unknown field `mass`"),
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

const MUG: &str = r#"
[[object]]
name = "mug"
shape = "compound"
position = [0.5, 0.2, 0.0]
rpy = [0.0, 0.0, 1.5707963267948966]
mass = 0.25
color = "white"
[[object.part]]
shape = "bowl"
size = [0.04, 0.09]
[[object.part]]
shape = "box"
size = [0.03, 0.012, 0.05]
position = [0.055, 0.0, 0.05]
"#;

#[test]
fn compounds_hulls_and_containers_parse_into_convex_parts() {
    let text = format!(
        "{MUG}\n[[obstacle]]\nname = \"bin\"\nshape = \"bin\"\nsize = [0.3, 0.2, 0.1]\nposition = [0.4, -0.4, 0.0]\n\
         [[object]]\nname = \"gem\"\nshape = \"hull\"\nmass = 0.05\nposition = [0.3, 0.0, 0.02]\n\
         points = [[0, 0, 0], [0.04, 0, 0], [0, 0.04, 0], [0, 0, 0.04], [0.01, 0.01, 0.01]]\n\
         [[object]]\nname = \"plate\"\nshape = \"plate\"\nsize = [0.11, 0.02]\nmass = 0.3\nposition = [0.6, 0.0, 0.0]\n"
    );
    let scene = parse(&text).unwrap();
    let mug = scene.body("mug").unwrap();
    // A bowl (floor + 16 slabs) and the handle, flattened.
    assert_eq!(mug.geometry.convex_parts().len(), 18);
    assert_eq!(mug.shape.as_compound().unwrap().shapes().len(), 18);
    // The handle is at +x of the mug's frame, turned 90 degrees: +y in the world.
    let aabb = mug
        .shape
        .compute_aabb(&astra_robots::geometry::to_parry_pose(&mug.pose));
    assert!((aabb.maxs.y - (0.2 + 0.07)).abs() < 1e-6, "{aabb:?}");
    assert!(aabb.mins.z.abs() < 1e-6 && (aabb.maxs.z - 0.09).abs() < 1e-6);
    let bin = scene.body("bin").unwrap();
    let aabb = bin
        .shape
        .compute_aabb(&astra_robots::geometry::to_parry_pose(&bin.pose));
    for (got, want) in [
        (aabb.mins.x, 0.25),
        (aabb.maxs.x, 0.55),
        (aabb.mins.y, -0.5),
        (aabb.maxs.y, -0.3),
        (aabb.mins.z, 0.0),
        (aabb.maxs.z, 0.1),
    ] {
        assert!((got as f64 - want).abs() < 1e-6, "{aabb:?}");
    }
    let gem = scene.body("gem").unwrap();
    // The interior point is not a hull vertex.
    assert_eq!(gem.shape.as_convex_polyhedron().unwrap().points().len(), 4);
    assert_eq!(scene.body("plate").unwrap().geometry.kind(), "compound");
}

/// The bowl's inner surface is where its definition puts it: a point on the cone between the
/// floor's edge and the rim, slightly inside, is free; slightly outside it is in a slab. Only
/// the floor comes within `wall` of the underside.
#[test]
fn dish_inner_surface_follows_its_definition() {
    use astra_control::scene::{BOWL_FLOOR, PLATE_FLOOR, dish_cone, dish_geometry};
    use parry3d::math::{Pose, Vector};
    for (radius, height, wall, floor) in [
        (0.08, 0.06, 0.006, BOWL_FLOOR),
        (0.1, 0.02, 0.005, PLATE_FLOOR),
    ] {
        let dish = dish_geometry(radius, height, wall, floor);
        for (i, (x, g)) in dish.convex_parts().iter().enumerate().skip(1) {
            let aabb = g
                .to_parry()
                .unwrap()
                .compute_aabb(&astra_robots::geometry::to_parry_pose(x));
            assert!(
                aabb.mins.z as f64 >= wall - 1e-6,
                "slab {i} reaches down to {}",
                aabb.mins.z
            );
        }
        let bowl = dish.to_parry().unwrap();
        let r0 = floor * radius;
        let (_, z0) = dish_cone(radius, height, wall, floor);
        for k in 0..64 {
            let theta = k as f64 * 0.1;
            for t in [0.2, 0.5, 0.8] {
                let r = r0 + t * (radius - r0);
                let z = z0 + t * (height - z0);
                // Normal to the cone in the radial plane, pointing into the bowl.
                let (dr, dz) = (radius - r0, height - z0);
                let n = (-dz / dr.hypot(dz), dr / dr.hypot(dz));
                for (off, inside) in [(0.001, true), (-0.002, false)] {
                    let rr = r + n.0 * off;
                    let zz = z + n.1 * off;
                    let p = Vector::new(
                        (rr * theta.cos()) as f32,
                        (rr * theta.sin()) as f32,
                        zz as f32,
                    );
                    let hit = bowl.contains_point(&Pose::IDENTITY, p);
                    assert_eq!(hit, !inside, "theta {theta} t {t} offset {off}");
                }
            }
        }
        // The floor: free just above, solid just below its top.
        assert!(!bowl.contains_point(
            &Pose::IDENTITY,
            Vector::new(0.0, 0.0, (wall + 0.001) as f32)
        ));
        assert!(bowl.contains_point(
            &Pose::IDENTITY,
            Vector::new(0.0, 0.0, (wall - 0.001) as f32)
        ));
    }
}

/// A compound scene body is checked part by part, and attaching it moves all its parts.
#[test]
fn collision_checks_see_compound_parts_and_attach_moves_them_all() {
    use astra_control::CollisionChecker;
    let panda = astra_robots::panda();
    let ready = panda.configuration("ready").unwrap().to_vec();
    let mut kin = astra_robots::KinematicsData::new(&panda);
    astra_robots::forward_kinematics(&panda, &mut kin, &ready).unwrap();
    let tcp = kin.pose(panda.tcp().unwrap()).translation.vector;
    // A large open bin whose cavity holds the hand at `ready` (in front of link 2): free. The same extents as a
    // solid box: in collision.
    let bin = format!(
        "[[obstacle]]\nname = \"bin\"\nshape = \"bin\"\nsize = [0.5, 0.5, 0.25]\nposition = [{}, {}, {}]\n",
        tcp.x + 0.1,
        tcp.y,
        tcp.z - 0.15
    );
    let solid = format!(
        "[[obstacle]]\nname = \"block\"\nshape = \"box\"\nsize = [0.5, 0.5, 0.25]\nposition = [{}, {}, {}]\n",
        tcp.x + 0.1,
        tcp.y,
        tcp.z - 0.15 + 0.125
    );
    let free = CollisionChecker::new(&panda, &parse(&bin).unwrap());
    assert_eq!(free.scene_names().len(), 5);
    let hit = free.first_collision(&mut free.data(), &ready).unwrap();
    assert!(
        hit.is_none(),
        "{:?} {tcp:?}",
        hit.map(|(a, b)| (free.body_name(a).to_string(), free.body_name(b).to_string()))
    );
    let blocked = CollisionChecker::new(&panda, &parse(&solid).unwrap());
    assert!(blocked.in_collision(&mut blocked.data(), &ready).unwrap());
    // Lower the bin until its floor meets the fingers: in collision again.
    let low = bin.replace(
        &format!("{}]", tcp.z - 0.15),
        &format!("{}]", tcp.z - 0.015),
    );
    let touching = CollisionChecker::new(&panda, &parse(&low).unwrap());
    assert!(touching.in_collision(&mut touching.data(), &ready).unwrap());

    let mut checker = CollisionChecker::new(&panda, &parse(MUG).unwrap());
    assert_eq!(checker.scene_names().len(), 18);
    checker.attach("mug", "panda_hand", &ready).unwrap();
    assert!(checker.scene_names().is_empty());
    assert_eq!(checker.attached_names().len(), 18);
    assert!(checker.attached_names().iter().all(|n| n == "mug"));
}
