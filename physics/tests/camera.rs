//! Rendering: the objects appear in their colours where the camera model projects them, depth
//! is the distance along the optical axis, PNG and GIF files are written.

use std::path::Path;

use astra_control::Scene;
use astra_physics::{Camera, Sim, SimOptions, save_gif};
use nalgebra::Point3;

fn tabletop() -> Scene {
    Scene::from_file(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/scenes/tabletop.toml"),
    )
    .unwrap()
}

/// The pixel a world point projects to.
fn project(camera: &Camera, p: Point3<f64>) -> (u32, u32, f64) {
    let pc = camera.pose.inverse() * p;
    let u = camera.fx * pc.x / pc.z + camera.cx;
    let v = camera.fy * pc.y / pc.z + camera.cy;
    (u as u32, v as u32, pc.z)
}

#[test]
fn objects_appear_in_their_colours_at_their_pixels() {
    let panda = astra_robots::panda();
    let scene = tabletop();
    let ready = panda.configuration("ready").unwrap().to_vec();
    let mut sim = Sim::new(&panda, &scene, &ready, &SimOptions::default()).unwrap();
    sim.step().unwrap();
    let camera = Camera::tabletop(320, 240);
    let frame = sim.render(&camera);
    let dir = std::env::temp_dir().join(format!("astra-camera-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    frame.save_png(&dir.join("rgb.png")).unwrap();
    frame.save_depth_png(&dir.join("depth.png")).unwrap();
    // The top face of the red cube (5 cm, centre at z = 2.5 cm).
    let (u, v, z) = project(&camera, Point3::new(0.5, 0.1, 0.05));
    let [r, g, b] = frame.pixel(u, v);
    assert!(
        r > 120 && r > 2 * g && r > 2 * b,
        "red cube pixel ({u}, {v}) = {:?}",
        [r, g, b]
    );
    let d = frame.depth[(v * 320 + u) as usize] as f64;
    assert!((d - z).abs() < 0.03, "depth {d} vs {z}");
    // The blue ball's top.
    let (u, v, _) = project(&camera, Point3::new(0.45, 0.25, 0.059));
    let [r, g, b] = frame.pixel(u, v);
    assert!(b > r && b > g, "blue ball pixel {:?}", [r, g, b]);
    // Sky in the top corner, nothing hit there.
    assert!(frame.depth[0].is_infinite());
    assert!(frame.pixel(0, 0)[2] > 200);
    // A white arm link: the elbow (link4 origin) at `ready`.
    let mut kin = astra_robots::KinematicsData::new(&panda);
    astra_robots::forward_kinematics(&panda, &mut kin, &ready).unwrap();
    let elbow = kin
        .pose(panda.link_id("panda_link4").unwrap())
        .translation
        .vector;
    let (u, v, _) = project(&camera, Point3::from(elbow));
    let [r, g, b] = frame.pixel(u, v);
    assert!(r > 150 && g > 150 && b > 150, "arm pixel {:?}", [r, g, b]);
    // A short GIF.
    let frames = vec![frame.clone(), sim.render(&camera)];
    save_gif(&frames, 10, &dir.join("run.gif")).unwrap();
    assert!(std::fs::metadata(dir.join("run.gif")).unwrap().len() > 1000);
    eprintln!("wrote {}", dir.display());
}
