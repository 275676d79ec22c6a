//! `astra sim` as a user runs it: planning then simulating, the JSON schema, bad inputs.

mod common;
use common::*;

use serde_json::Value;

/// Plans ready → a fixed configuration over the tabletop into `file` (`astra plan --out`),
/// with `extra` options.
fn plan_into(file: &std::path::Path, extra: &[&str]) {
    let scene = scene("tabletop.toml");
    let mut args = vec![
        "plan",
        "--scene",
        &scene,
        "--goal-q",
        "0.6,-0.5,0,-2.2,0,1.8,0.785",
    ];
    args.extend_from_slice(extra);
    args.extend_from_slice(&["--out", file.to_str().unwrap()]);
    let out = astra(&args);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// `astra sim` over the tabletop executing trajectory file `file`, with `extra` options.
fn sim_file(file: &std::path::Path, extra: &[&str]) -> std::process::Output {
    let scene = scene("tabletop.toml");
    let mut args = vec![
        "sim",
        "--scene",
        &scene,
        "--trajectory",
        file.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    astra(&args)
}

#[test]
fn a_planned_trajectory_is_executed_and_held() {
    let dir = std::env::temp_dir().join(format!("astra-cli-sim-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("plan.json");
    plan_into(&file, &["--speed", "0.5"]);
    let out = sim_file(&file, &["--json"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    let err = v["max_tracking_error_rad"].as_f64().unwrap();
    assert!(err < 5e-3, "tracking error {err}");
    // Every command passed the controller's checks; none stopped the arm.
    assert!(v["stopped"].is_null(), "{}", v["stopped"]);
    assert!(v["steps"].as_u64().unwrap() > 1000);
    assert!(v["wall_time_s"].as_f64().unwrap() > 0.0);
    let q: Vec<f64> = v["final"]["q"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    assert!(
        (q[0] - 0.6).abs() < 2e-3 && (q[3] + 2.2).abs() < 2e-3,
        "{q:?}"
    );
    // The objects rest where the scene puts them (the can stands upright: centre at 6 cm).
    let can = &v["final"]["objects"]["green_can"]["position"];
    assert!((can[2].as_f64().unwrap() - 0.06).abs() < 2e-3, "{can}");
    assert!(v["final"]["gripper_width"].as_f64().is_some());
}

#[test]
fn render_writes_an_animated_gif() {
    let gif = std::env::temp_dir().join(format!("astra-cli-sim-{}.gif", std::process::id()));
    let out = astra(&[
        "sim",
        "--scene",
        &scene("tabletop.toml"),
        "--duration",
        "0.3",
        "--render",
        gif.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let bytes = std::fs::read(&gif).unwrap();
    assert_eq!(&bytes[..6], b"GIF89a");
    assert!(bytes.len() > 5000);
}

#[test]
fn snapshot_writes_rgb_and_depth_pngs_of_the_clutter_scene() {
    let snap = std::env::temp_dir().join(format!("astra-cli-snap-{}.png", std::process::id()));
    let out = astra(&[
        "sim",
        "--scene",
        &scene("clutter.toml"),
        "--duration",
        "0.2",
        "--snapshot",
        snap.to_str().unwrap(),
        "--json",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["final"]["objects"].as_object().unwrap().len(), 10);
    for (path, color, depth) in [
        (snap.clone(), png::ColorType::Rgb, png::BitDepth::Eight),
        (
            snap.with_extension("depth.png"),
            png::ColorType::Grayscale,
            png::BitDepth::Sixteen,
        ),
    ] {
        let decoder =
            png::Decoder::new(std::io::BufReader::new(std::fs::File::open(&path).unwrap()));
        let reader = decoder.read_info().unwrap();
        let info = reader.info();
        assert_eq!((info.width, info.height), (320, 240), "{}", path.display());
        assert_eq!((info.color_type, info.bit_depth), (color, depth));
    }
}

#[test]
fn bad_inputs_exit_nonzero() {
    let out = astra(&["sim", "--scene", "/no/such/scene.toml"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("/no/such/scene.toml"));
    let bad = std::env::temp_dir().join(format!("astra-bad-traj-{}.json", std::process::id()));
    std::fs::write(&bad, "{\"joint_names\": []}").unwrap();
    let out = sim_file(&bad, &[]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("not a trajectory file"));
    // A planned file whose later sample goes back in time, or is short of a joint, is refused
    // before anything runs, naming the sample.
    let file = std::env::temp_dir().join(format!("astra-sim-plan-{}.json", std::process::id()));
    plan_into(&file, &[]);
    let good: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&file).unwrap()).unwrap();
    for (what, edit) in [("times must increase", "t"), ("values each", "q")] {
        let mut v = good.clone();
        if edit == "t" {
            v["samples"][5]["t"] = v["samples"][4]["t"].clone();
        } else {
            v["samples"][7]["q"].as_array_mut().unwrap().pop();
        }
        let text = v.to_string();
        std::fs::write(&bad, text).unwrap();
        let out = sim_file(&bad, &[]);
        assert!(!out.status.success(), "{what}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(what), "{what}: {err}");
    }
}
