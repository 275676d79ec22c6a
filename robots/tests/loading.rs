//! Loading URDFs: meshes, package paths, other robots, and every bad-input case with its error.

use std::path::{Path, PathBuf};

use astra_robots::{Geometry, LoadOptions, RobotError, RobotModel, SidecarSource};

/// A fresh, empty folder under the target directory (no temp-dir crate needed).
fn scratch(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// A binary STL of an axis-aligned box with the given half extents (12 triangles).
fn box_stl(h: [f32; 3]) -> Vec<u8> {
    let c = |sx: f32, sy: f32, sz: f32| [sx * h[0], sy * h[1], sz * h[2]];
    let v = [
        c(-1., -1., -1.),
        c(1., -1., -1.),
        c(1., 1., -1.),
        c(-1., 1., -1.),
        c(-1., -1., 1.),
        c(1., -1., 1.),
        c(1., 1., 1.),
        c(-1., 1., 1.),
    ];
    let faces = [
        [0, 2, 1],
        [0, 3, 2],
        [4, 5, 6],
        [4, 6, 7],
        [0, 1, 5],
        [0, 5, 4],
        [2, 3, 7],
        [2, 7, 6],
        [1, 2, 6],
        [1, 6, 5],
        [0, 4, 7],
        [0, 7, 3],
    ];
    let mut out = vec![0u8; 80];
    out.extend_from_slice(&(faces.len() as u32).to_le_bytes());
    for f in faces {
        out.extend_from_slice(&[0u8; 12]);
        for i in f {
            for x in v[i] {
                out.extend_from_slice(&x.to_le_bytes());
            }
        }
        out.extend_from_slice(&[0u8; 2]);
    }
    out
}

const TWO_LINKS: &str = r#"<robot name="two">
  <link name="base"/>
  <link name="tip"/>
  <joint name="j" type="revolute">
    <parent link="base"/><child link="tip"/>
    <origin xyz="0 0 0.1" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1" upper="1" effort="1" velocity="1"/>
  </joint>
</robot>"#;

fn load_str(xml: &str) -> Result<RobotModel, RobotError> {
    RobotModel::from_urdf_str(xml, None, &LoadOptions::default())
}

#[test]
fn urdf_with_stl_and_obj_collision_meshes_loads() {
    let dir = scratch("mesh_robot");
    let pkg = dir.join("my_robot_description");
    std::fs::create_dir_all(pkg.join("meshes")).unwrap();
    std::fs::write(pkg.join("meshes/base.stl"), box_stl([0.1, 0.2, 0.05])).unwrap();
    std::fs::write(
        pkg.join("meshes/tip.obj"),
        "# tetrahedron\nv 0 0 0\nv 0.1 0 0\nv 0 0.1 0\nv 0 0 0.1\nf 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n",
    )
    .unwrap();
    std::fs::create_dir_all(pkg.join("urdf")).unwrap();
    let urdf = r#"<robot name="meshy">
      <link name="base">
        <visual><geometry><mesh filename="package://my_robot_description/meshes/base.dae"/></geometry></visual>
        <collision><geometry><mesh filename="package://my_robot_description/meshes/base.stl" scale="2 1 1"/></geometry></collision>
      </link>
      <link name="tip">
        <collision><origin xyz="0 0 0.05"/><geometry><mesh filename="../meshes/tip.obj"/></geometry></collision>
      </link>
      <joint name="j" type="continuous"><parent link="base"/><child link="tip"/><axis xyz="0 1 0"/></joint>
    </robot>"#;
    let path = pkg.join("urdf/meshy.urdf");
    std::fs::write(&path, urdf).unwrap();
    let model = RobotModel::from_urdf_file(&path).unwrap();
    assert_eq!(model.collision_shapes().len(), 2);
    let Geometry::ConvexMesh { points, .. } = &model.collision_shapes()[0].geometry else {
        panic!("expected a mesh");
    };
    let max_x = points.iter().map(|p| p.x).fold(f64::MIN, f64::max);
    assert!((max_x - 0.2).abs() < 1e-6, "scale applied: {max_x}");
    assert!(
        model.collision_shapes()[0]
            .shape
            .as_convex_polyhedron()
            .is_some()
    );
    // The COLLADA visual cannot be read: skipped with a warning.
    assert_eq!(model.warnings().len(), 1, "{:?}", model.warnings());
    assert!(model.warnings()[0].contains("base.dae"));
    assert!(model.visual_shapes()[0].geometry.is_none());
    // Continuous joint: infinite position limits.
    assert!(model.dof_limits(0).upper.is_infinite());
}

#[test]
fn package_paths_resolve_through_search_paths() {
    let dir = scratch("search_path");
    std::fs::create_dir_all(dir.join("pkgs/arm/meshes")).unwrap();
    std::fs::write(dir.join("pkgs/arm/meshes/l.stl"), box_stl([0.1, 0.1, 0.1])).unwrap();
    let urdf = r#"<robot name="r"><link name="base"><collision><geometry>
      <mesh filename="package://arm/meshes/l.stl"/></geometry></collision></link></robot>"#;
    let elsewhere = dir.join("urdf");
    std::fs::create_dir_all(&elsewhere).unwrap();
    let err =
        RobotModel::from_urdf_str(urdf, Some(&elsewhere), &LoadOptions::default()).unwrap_err();
    assert!(matches!(err, RobotError::MissingMesh { .. }), "{err}");
    let options = LoadOptions {
        search_paths: vec![dir.join("pkgs")],
        sidecar: SidecarSource::None,
    };
    let model = RobotModel::from_urdf_str(urdf, Some(&elsewhere), &options).unwrap();
    assert_eq!(model.collision_shapes().len(), 1);
}

#[test]
fn a_urdf_without_sidecar_loads_and_gets_defaults() {
    let model = load_str(TWO_LINKS).unwrap();
    assert_eq!(model.nq(), 1);
    assert!(model.configurations().is_empty());
    assert_eq!(model.base(), model.root());
    assert_eq!(model.tcp(), None);
    assert_eq!(model.dof_limits(0).acceleration, None);
    let q = model.parse_configuration("0.5").unwrap();
    assert_eq!(q, vec![0.5]);
}

#[test]
fn the_panda_file_on_disk_equals_the_built_in_one() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("franka_panda/panda.urdf");
    let disk = RobotModel::from_urdf_file(&path).unwrap();
    let built_in = astra_robots::panda();
    assert_eq!(disk.nq(), built_in.nq());
    assert_eq!(disk.configurations(), built_in.configurations());
    assert_eq!(
        disk.allowed_collision_pairs(),
        built_in.allowed_collision_pairs()
    );
    assert_eq!(disk.dof_limits(3), built_in.dof_limits(3));
    assert_eq!(disk.safety_margin(), 0.01);
}

#[test]
fn the_panda_model_has_the_published_limits_inertials_and_geometry() {
    let panda = astra_robots::panda();
    let names = panda.dof_names();
    assert_eq!(
        names,
        [
            "panda_joint1",
            "panda_joint2",
            "panda_joint3",
            "panda_joint4",
            "panda_joint5",
            "panda_joint6",
            "panda_joint7",
            "panda_finger_joint1"
        ]
    );
    let expect = [
        (-2.8973, 2.8973, 2.175, 15.0, 7500.0, 87.0),
        (-1.7628, 1.7628, 2.175, 7.5, 3750.0, 87.0),
        (-2.8973, 2.8973, 2.175, 10.0, 5000.0, 87.0),
        (-3.0718, -0.0698, 2.175, 12.5, 6250.0, 87.0),
        (-2.8973, 2.8973, 2.61, 15.0, 7500.0, 12.0),
        (-0.0175, 3.7525, 2.61, 20.0, 10000.0, 12.0),
        (-2.8973, 2.8973, 2.61, 20.0, 10000.0, 12.0),
    ];
    for (i, (lo, hi, v, a, j, e)) in expect.iter().enumerate() {
        let l = panda.dof_limits(i);
        assert_eq!((l.lower, l.upper, l.velocity, l.effort), (*lo, *hi, *v, *e));
        assert_eq!((l.acceleration, l.jerk), (Some(*a), Some(*j)));
    }
    let finger = panda.dof_limits(7);
    assert_eq!(
        (finger.lower, finger.upper, finger.velocity),
        (0.0, 0.04, 0.2)
    );
    let right = panda.joint(panda.joint_id("panda_finger_joint2").unwrap());
    assert!(right.mimic.is_some() && right.dof.is_none());
    let mass: f64 = panda
        .links()
        .iter()
        .filter_map(|l| l.inertial.map(|i| i.mass))
        .sum();
    // Links 0..7 16.69 kg, hand 0.73, fingers 2 × 0.015 (franka-panda.md §3.1, §3.2).
    assert!((mass - (16.69 + 0.73 + 0.03)).abs() < 0.01, "{mass}");
    // Capsules per arm link (radius r0 + 0.01 margin) and four boxes per finger.
    let count = |link: &str, kind: &str| {
        let id = panda.link_id(link).unwrap();
        panda
            .collision_shapes()
            .iter()
            .filter(|c| c.link == id && c.geometry.kind() == kind)
            .count()
    };
    assert_eq!(count("panda_link1", "capsule"), 1);
    assert_eq!(count("panda_link5", "capsule"), 2);
    assert_eq!(count("panda_leftfinger", "box"), 4);
    assert_eq!(count("panda_rightfinger", "box"), 4);
    // link1: franka_ros r0 0.06 + 0.01 margin, lower end raised to the mesh bottom (URDF header).
    let link1 = panda
        .collision_shapes()
        .iter()
        .find(|c| c.link == panda.link_id("panda_link1").unwrap())
        .unwrap();
    assert_eq!(
        link1.geometry,
        Geometry::Capsule {
            radius: 0.07,
            length: 0.142
        }
    );
}

/// Every bad input yields its own error, naming the problem, and never panics.
#[test]
fn bad_inputs_give_typed_errors() {
    let missing = RobotModel::from_urdf_file("/no/such/robot.urdf").unwrap_err();
    assert!(matches!(missing, RobotError::Io { .. }));
    assert!(missing.to_string().contains("/no/such/robot.urdf"));
    // A device is not read for ever: as the URDF, and as a mesh it names (only files are
    // meshes).
    let device = RobotModel::from_urdf_file("/dev/zero").unwrap_err();
    assert!(matches!(device, RobotError::Io { .. }), "{device}");
    assert!(
        device.to_string().contains("not a regular file"),
        "{device}"
    );
    let mesh = load_str(&TWO_LINKS.replace(
        "<link name=\"tip\"/>",
        r#"<link name="tip"><collision><geometry><mesh filename="/dev/zero"/></geometry></collision></link>"#,
    ))
    .unwrap_err();
    assert!(matches!(mesh, RobotError::MissingMesh { .. }), "{mesh}");
    assert!(mesh.to_string().contains("`/dev/zero` not found"), "{mesh}");

    let syntax = load_str("<robot name=\"x\">\n  <link name=\"a\">\n</robot>").unwrap_err();
    match &syntax {
        RobotError::XmlSyntax { location, .. } => {
            assert_eq!(location.position.map(|p| p.0), Some(3))
        }
        other => panic!("expected a syntax error, got {other}"),
    }

    // (what, URDF text, the expected variant, a phrase the message must contain)
    type Case = (&'static str, String, fn(&RobotError) -> bool, &'static str);
    let cases: Vec<Case> = vec![
        (
            "unknown parent",
            TWO_LINKS.replace("<parent link=\"base\"/>", "<parent link=\"bse\"/>"),
            |e| matches!(e, RobotError::UnknownLink { role: "parent", .. }),
            "bse",
        ),
        (
            "unknown child",
            TWO_LINKS.replace("<child link=\"tip\"/>", "<child link=\"tpi\"/>"),
            |e| matches!(e, RobotError::UnknownLink { role: "child", .. }),
            "tpi",
        ),
        (
            "cycle",
            TWO_LINKS.replace(
                "</robot>",
                r#"<joint name="back" type="fixed"><parent link="tip"/><child link="base"/></joint></robot>"#,
            ),
            |e| matches!(e, RobotError::Cycle { .. }),
            "cycle",
        ),
        (
            "two roots",
            TWO_LINKS.replace("<link name=\"tip\"/>", "<link name=\"tip\"/><link name=\"stray\"/>"),
            |e| matches!(e, RobotError::RootCount { .. }),
            "stray",
        ),
        (
            "lower > upper",
            TWO_LINKS.replace("lower=\"-1\" upper=\"1\"", "lower=\"1\" upper=\"-1\""),
            |e| matches!(e, RobotError::InvalidLimits { .. }),
            "lower limit 1 > upper limit -1",
        ),
        (
            "NaN",
            TWO_LINKS.replace("xyz=\"0 0 0.1\"", "xyz=\"0 NaN 0.1\""),
            |e| matches!(e, RobotError::InvalidNumber { .. }),
            "NaN",
        ),
        (
            "infinite",
            TWO_LINKS.replace("velocity=\"1\"", "velocity=\"inf\""),
            |e| matches!(e, RobotError::InvalidNumber { .. }),
            "infinite",
        ),
        (
            "not a number",
            TWO_LINKS.replace("rpy=\"0 0 0\"", "rpy=\"0 zero 0\""),
            |e| matches!(e, RobotError::InvalidNumber { .. }),
            "`zero` is not a number",
        ),
        (
            "zero axis",
            TWO_LINKS.replace("<axis xyz=\"0 0 1\"/>", "<axis xyz=\"0 0 0\"/>"),
            |e| matches!(e, RobotError::ZeroAxis { .. }),
            "zero axis",
        ),
        (
            "missing mesh",
            TWO_LINKS.replace(
                "<link name=\"tip\"/>",
                r#"<link name="tip"><collision><geometry><mesh filename="meshes/nowhere.stl"/></geometry></collision></link>"#,
            ),
            |e| matches!(e, RobotError::MissingMesh { .. }),
            "nowhere.stl",
        ),
        (
            "floating joint",
            TWO_LINKS.replace("type=\"revolute\"", "type=\"floating\""),
            |e| matches!(e, RobotError::UnsupportedJoint { .. }),
            "unsupported",
        ),
        (
            "planar joint",
            TWO_LINKS.replace("type=\"revolute\"", "type=\"planar\""),
            |e| matches!(e, RobotError::UnsupportedJoint { .. }),
            "planar",
        ),
        (
            "duplicate link",
            TWO_LINKS.replace("<link name=\"tip\"/>", "<link name=\"tip\"/><link name=\"tip\"/>"),
            |e| matches!(e, RobotError::DuplicateName { kind: "link", .. }),
            "duplicate link name `tip`",
        ),
        (
            "missing limit",
            TWO_LINKS.replace("<limit lower=\"-1\" upper=\"1\" effort=\"1\" velocity=\"1\"/>", ""),
            |e| matches!(e, RobotError::MissingLimit { .. }),
            "no <limit>",
        ),
        (
            "mimic of unknown joint",
            TWO_LINKS.replace("<axis xyz=\"0 0 1\"/>", "<axis xyz=\"0 0 1\"/><mimic joint=\"ghost\"/>"),
            |e| matches!(e, RobotError::InvalidMimic { .. }),
            "ghost",
        ),
        (
            "negative box",
            TWO_LINKS.replace(
                "<link name=\"tip\"/>",
                r#"<link name="tip"><collision><geometry><box size="0.1 -0.1 0.1"/></geometry></collision></link>"#,
            ),
            |e| matches!(e, RobotError::InvalidGeometry { .. }),
            "box size",
        ),
        (
            "wrong root element",
            "<robto name=\"x\"/>".to_string(),
            |e| matches!(e, RobotError::InvalidUrdf { .. }),
            "expected <robot>",
        ),
    ];
    for (what, xml, is_expected, needle) in cases {
        let err = load_str(&xml).expect_err(what);
        let msg = err.to_string();
        assert!(is_expected(&err), "{what}: unexpected error {msg}");
        assert!(
            msg.contains(needle),
            "{what}: message `{msg}` lacks `{needle}`"
        );
    }
    // Errors about one element carry its line.
    let err = load_str(&TWO_LINKS.replace("lower=\"-1\" upper=\"1\"", "lower=\"1\" upper=\"-1\""))
        .unwrap_err();
    assert!(err.to_string().starts_with("<string>:4:"), "{err}");
}

#[test]
fn a_corrupt_collision_mesh_is_an_error() {
    let dir = scratch("corrupt_mesh");
    std::fs::write(dir.join("bad.stl"), b"this is not an stl").unwrap();
    std::fs::write(dir.join("flat.obj"), "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\n").unwrap();
    for (file, needle) in [("bad.stl", "STL"), ("flat.obj", "degenerate")] {
        let urdf = format!(
            r#"<robot name="r"><link name="a"><collision><geometry><mesh filename="{file}"/></geometry></collision></link></robot>"#
        );
        let err =
            RobotModel::from_urdf_str(&urdf, Some(&dir), &LoadOptions::default()).unwrap_err();
        assert!(matches!(err, RobotError::InvalidMesh { .. }), "{err}");
        assert!(err.to_string().contains(needle), "{err}");
    }
}

#[test]
fn bad_sidecars_name_the_key() {
    let cases = [
        ("tcp = \"nowhere\"", "`tcp`: unknown link `nowhere`"),
        (
            "[joints.jj]\nacceleration = 1.0",
            "`joints.jj`: unknown joint",
        ),
        ("[joints.j]\njerk = -1.0", "`joints.j.jerk`"),
        ("[configurations]\nhome = [0.0, 1.0]", "2 values given"),
        ("[configurations]\nhome = [2.0]", "outside its limits"),
        ("colour = 1", "unknown field `colour`"),
        (
            "[collision]\nallowed_pairs = [[\"base\", \"tpi\"]]",
            "unknown link `tpi`",
        ),
        ("base = \"panda_link0\"\ntcp = ", "line 2, column 7"),
        (
            "[gripper]\nhand = \"palm\"\nfingers = [\"tip\"]",
            "`gripper.hand`: unknown link `palm`",
        ),
        (
            "[gripper]\nhand = \"tip\"\nfingers = [\"base\"]",
            "`base` is not a link below the hand `tip`",
        ),
        (
            "[gripper]\nhand = \"base\"\nfingers = []",
            "`gripper.fingers`: give at least one",
        ),
        (
            "[gripper]\nhand = \"base\"\nfingers = [\"tip\", \"tip\"]",
            "`tip` is listed twice",
        ),
        ("[gripper]\nhand = \"base\"", "missing field `fingers`"),
    ];
    for (text, needle) in cases {
        let options = LoadOptions {
            search_paths: vec![],
            sidecar: SidecarSource::Text(text.to_string()),
        };
        let err = RobotModel::from_urdf_str(TWO_LINKS, None, &options).expect_err(text);
        assert!(matches!(err, RobotError::Sidecar { .. }), "{err}");
        assert!(
            err.to_string().contains(needle),
            "`{text}`: `{err}` lacks `{needle}`"
        );
    }
}

/// A sidecar's `[gripper]` names the hand and its fingers; without one there is none.
#[test]
fn the_gripper_comes_from_the_sidecar() {
    let options = LoadOptions {
        search_paths: vec![],
        sidecar: SidecarSource::Text("[gripper]\nhand = \"base\"\nfingers = [\"tip\"]".into()),
    };
    let m = RobotModel::from_urdf_str(TWO_LINKS, None, &options).unwrap();
    assert_eq!(m.hand(), Some(m.link_id("base").unwrap()));
    assert_eq!(m.fingers(), &[m.link_id("tip").unwrap()]);
    let bare = load_str(TWO_LINKS).unwrap();
    assert_eq!(bare.hand(), None);
    assert!(bare.fingers().is_empty());
}

/// The named configurations are free of self-collision between the pairs the sidecar does not
/// allow (a check of the authored geometry and allowed pairs).
#[test]
fn named_configurations_are_free_of_self_collision() {
    use astra_robots::geometry::to_parry_pose;
    use astra_robots::{KinematicsData, forward_kinematics};
    let panda = astra_robots::panda();
    let mut data = KinematicsData::new(&panda);
    let shapes = panda.collision_shapes();
    for (name, q) in panda.configurations() {
        forward_kinematics(&panda, &mut data, q).unwrap();
        for (i, a) in shapes.iter().enumerate() {
            for b in &shapes[i + 1..] {
                if panda.is_collision_allowed(a.link, b.link) {
                    continue;
                }
                let pa = to_parry_pose(&(data.pose(a.link) * a.origin));
                let pb = to_parry_pose(&(data.pose(b.link) * b.origin));
                let hit =
                    parry3d::query::intersection_test(&pa, a.shape.as_ref(), &pb, b.shape.as_ref())
                        .unwrap()
                        .intersecting;
                assert!(
                    !hit,
                    "{name}: {} collides with {}",
                    panda.link(a.link).name,
                    panda.link(b.link).name
                );
            }
        }
    }
}
