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

/// Where the ray through the centre of pixel (`u`, `v`) meets the plane `z = plane_z`: its
/// depth along the optical axis and its distance along the ray.
fn plane_depth(camera: &Camera, u: u32, v: u32, plane_z: f64) -> (f64, f64) {
    let dc = nalgebra::Vector3::new(
        (f64::from(u) + 0.5 - camera.cx) / camera.fx,
        (f64::from(v) + 0.5 - camera.cy) / camera.fy,
        1.0,
    );
    let dw = camera.pose.rotation * dc;
    let eye = camera.pose.translation.vector;
    let t = (plane_z - eye.z) / dw.z;
    (t * dc.z, t * dw.norm())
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
    // Depth exactly, where the ray through a pixel's centre meets a known plane: the table top
    // (z = 0) at pixels far from the image centre, where the distance along the ray is 4-12 %
    // longer than the depth along the optical axis, and the cube's top face (z = 0.05).
    for (p, plane_z) in [
        (Point3::new(0.25, -0.6, 0.0), 0.0),
        (Point3::new(0.9, 0.6, 0.0), 0.0),
        (Point3::new(0.2, 0.5, 0.0), 0.0),
        (Point3::new(0.5, 0.1, 0.05), 0.05),
    ] {
        let (u, v, _) = project(&camera, p);
        let (expected, along_ray) = plane_depth(&camera, u, v, plane_z);
        let d = f64::from(frame.depth[(v * 320 + u) as usize]);
        assert!(
            (d - expected).abs() < 2e-4,
            "pixel ({u}, {v}) on z = {plane_z}: depth {d}, expected {expected} (the distance along the ray is {along_ray})"
        );
    }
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
    // Read back: two 320 x 240 frames at 10 cs, the red cube's pixel within 32 per channel of
    // the rendered frame's after the GIF's palette quantisation.
    let (u, v, _) = project(&camera, Point3::new(0.5, 0.1, 0.05));
    let mut options = gif::DecodeOptions::new();
    options.set_color_output(gif::ColorOutput::RGBA);
    let mut decoder = options
        .read_info(std::fs::File::open(dir.join("run.gif")).unwrap())
        .unwrap();
    let mut n = 0;
    while let Some(f) = decoder.read_next_frame().unwrap() {
        assert_eq!((f.width, f.height, f.delay), (320, 240, 10));
        let i = 4 * (v * 320 + u) as usize;
        let gif_rgb = [f.buffer[i], f.buffer[i + 1], f.buffer[i + 2]];
        let rendered = frames[n].pixel(u, v);
        let [r, g, b] = gif_rgb;
        assert!(
            r > 2 * g && r > 2 * b && (0..3).all(|c| gif_rgb[c].abs_diff(rendered[c]) <= 32),
            "GIF frame {n}: {gif_rgb:?}, rendered {rendered:?}"
        );
        // And the whole frame close to the rendered one (mean per channel and pixel).
        let err: u64 = f
            .buffer
            .chunks_exact(4)
            .zip(frames[n].rgb.chunks_exact(3))
            .map(|(g, r)| (0..3).map(|c| u64::from(g[c].abs_diff(r[c]))).sum::<u64>())
            .sum();
        let mean = err as f64 / (3.0 * 320.0 * 240.0);
        eprintln!("GIF frame {n}: mean error {mean:.2} per channel");
        assert!(
            mean < 1.0,
            "GIF frame {n}: mean error {mean:.2} per channel"
        );
        n += 1;
    }
    assert_eq!(n, 2);
    eprintln!("wrote {}", dir.display());
}

/// Frames of different sizes are a named error, and nothing is written.
#[test]
fn a_gif_of_frames_of_different_sizes_is_refused() {
    let frame = |w: u32, h: u32| astra_physics::Frame {
        width: w,
        height: h,
        rgb: vec![128; (3 * w * h) as usize],
        depth: vec![f32::INFINITY; (w * h) as usize],
    };
    let dir = std::env::temp_dir().join(format!("astra-gif-sizes-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("bad.gif");
    let e = save_gif(&[frame(4, 3), frame(4, 3), frame(5, 3)], 10, &path)
        .unwrap_err()
        .to_string();
    assert!(e.contains("frame 2") && e.contains("5 x 3"), "{e}");
    assert!(!path.exists());
    // One colour: an exact one-entry palette.
    save_gif(&[frame(4, 3)], 10, &path).unwrap();
    let mut options = gif::DecodeOptions::new();
    options.set_color_output(gif::ColorOutput::RGBA);
    let mut decoder = options
        .read_info(std::fs::File::open(&path).unwrap())
        .unwrap();
    let f = decoder.read_next_frame().unwrap().expect("one frame");
    assert_eq!(&f.buffer[..4], &[128, 128, 128, 255]);
    let _ = std::fs::remove_dir_all(&dir);
}

/// A frame before the first step is the scene, and rendering it changes nothing: the arm and
/// the objects then move exactly as in a simulation that was not rendered. (Rendering at step
/// 0 once ran collision detection to fill the broad phase, which took the bodies' pending
/// changes from the first step: nothing moved after it.)
#[test]
fn rendering_before_the_first_step_shows_the_scene_and_changes_nothing() {
    let panda = astra_robots::panda();
    let scene = tabletop();
    let ready = panda.configuration("ready").unwrap().to_vec();
    let mut rendered = Sim::new(&panda, &scene, &ready, &SimOptions::default()).unwrap();
    let mut plain = Sim::new(&panda, &scene, &ready, &SimOptions::default()).unwrap();
    let camera = Camera::tabletop(160, 120);
    let frame = rendered.render(&camera);
    let (u, v, z) = project(&camera, Point3::new(0.5, 0.1, 0.05));
    let [r, g, b] = frame.pixel(u, v);
    assert!(
        r > 120 && r > 2 * g && r > 2 * b,
        "red cube pixel {:?}",
        [r, g, b]
    );
    assert!((f64::from(frame.depth[(v * 160 + u) as usize]) - z).abs() < 0.03);
    let mut goal = ready.clone();
    goal[0] += 0.3;
    let zero = vec![0.0; goal.len()];
    for sim in [&mut rendered, &mut plain] {
        sim.command(&goal, &zero).unwrap();
        for _ in 0..500 {
            sim.step().unwrap();
        }
    }
    let (q, q_plain) = (rendered.joint_positions(), plain.joint_positions());
    assert_eq!(q, q_plain);
    assert!(
        q[0] - ready[0] > 0.1,
        "the arm moved: q1 {} -> {}",
        ready[0],
        q[0]
    );
    for name in rendered.object_names() {
        assert_eq!(
            rendered.object_state(name),
            plain.object_state(name),
            "{name}"
        );
    }
    // And the frame after the steps (through the broad phase) shows the arm where it went.
    let after = rendered.render(&camera);
    let changed = frame
        .rgb
        .chunks(3)
        .zip(after.rgb.chunks(3))
        .filter(|(a, b)| a != b)
        .count();
    assert!(changed > 100, "{changed} pixels changed");
}
