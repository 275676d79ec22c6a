//! The `astra robot` commands as a user runs them: output schemas, batch input, errors.

use std::io::Write;
use std::path::Path;
use std::process::{Command, Output, Stdio};

use serde_json::Value;

/// `astra ARGS` running, its standard streams piped.
fn spawn(args: &[&str]) -> std::process::Child {
    Command::new(env!("CARGO_BIN_EXE_astra"))
        .args(args)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("astra runs")
}

fn astra(args: &[&str], stdin: Option<&str>) -> Output {
    let mut child = spawn(args);
    if let Some(input) = stdin {
        child
            .stdin
            .take()
            .unwrap()
            .write_all(input.as_bytes())
            .unwrap();
    } else {
        drop(child.stdin.take());
    }
    child.wait_with_output().unwrap()
}

fn stdout_json(out: &Output) -> Value {
    assert!(
        out.status.success(),
        "stderr: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("valid JSON")
}

fn vec3(v: &Value) -> [f64; 3] {
    let a = v.as_array().unwrap();
    [
        a[0].as_f64().unwrap(),
        a[1].as_f64().unwrap(),
        a[2].as_f64().unwrap(),
    ]
}

#[test]
fn fk_json_at_ready_gives_the_reference_tcp_pose() {
    let out = astra(
        &[
            "robot",
            "fk",
            "--q",
            "ready",
            "--frames",
            "panda_hand_tcp,panda_link8",
            "--json",
        ],
        None,
    );
    let v = stdout_json(&out);
    assert_eq!(v["q"].as_array().unwrap().len(), 8);
    let tcp = &v["frames"]["panda_hand_tcp"];
    let p = vec3(&tcp["position"]);
    for (a, b) in p.iter().zip([0.3068906, 0.0, 0.4868821]) {
        assert!((a - b).abs() < 1e-6, "{p:?}");
    }
    let q = tcp["quaternion_xyzw"].as_array().unwrap();
    assert!((q[0].as_f64().unwrap().abs() - 1.0).abs() < 1e-9);
    let m = tcp["matrix"].as_array().unwrap();
    assert_eq!(m.len(), 4);
    assert_eq!(
        m[3].as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect::<Vec<_>>(),
        [0.0, 0.0, 0.0, 1.0]
    );
    assert_eq!(v["frames"].as_object().unwrap().len(), 2);
}

#[test]
fn fk_without_frames_reports_all_and_prefix_configurations_pad_with_clamped_zeros() {
    let v = stdout_json(&astra(
        &["robot", "fk", "--q", "0,-0.5,0,-2,0,1.5,0.8", "--json"],
        None,
    ));
    assert_eq!(v["frames"].as_object().unwrap().len(), 13);
    let q: Vec<f64> = v["q"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    assert_eq!(q[7], 0.0);
    // Only the first value given: joint 4 (limits [-3.0718, -0.0698]) gets 0 clamped = -0.0698.
    let v = stdout_json(&astra(&["robot", "fk", "--q", "0.1", "--json"], None));
    assert_eq!(v["q"][3].as_f64().unwrap(), -0.0698);
}

#[test]
fn fk_batch_reads_json_lines_and_reports_the_bad_line_after_the_good_ones() {
    let input = "[0, -0.785, 0, -2.356, 0, 1.571, 0.785]\nready\n\n[0, 0, 0, -0.1, 0, 3.14, 0.78, 0.04]\n[1, \"x\"]\n";
    let out = astra(
        &["robot", "fk", "--q-file", "-", "--frames", "panda_hand_tcp"],
        Some(input),
    );
    assert!(!out.status.success());
    let stdout = String::from_utf8(out.stdout).unwrap();
    let lines: Vec<Value> = stdout
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 3);
    assert_eq!(lines[2]["q"][7].as_f64().unwrap(), 0.04);
    let stderr = String::from_utf8(out.stderr).unwrap();
    assert!(stderr.contains("<stdin>:5"), "{stderr}");
    assert_eq!(stderr.trim().lines().count(), 1, "one-line error: {stderr}");
}

/// `--q-file -` answers each line as it arrives (the pipe still open), and a line that never
/// ends (a device writing one endless line) is refused at `MAX_LINE_BYTES` instead of being
/// buffered whole (issue 18).
#[test]
fn fk_batch_streams_lines_and_refuses_an_endless_one() {
    use std::io::{BufRead, BufReader, Read};
    let mut child = spawn(&["robot", "fk", "--q-file", "-", "--frames", "panda_hand_tcp"]);
    let mut stdin = child.stdin.take().unwrap();
    let mut stdout = BufReader::new(child.stdout.take().unwrap());
    stdin.write_all(b"ready\n").unwrap();
    stdin.flush().unwrap();
    let mut first = String::new();
    stdout.read_line(&mut first).unwrap();
    let v: Value = serde_json::from_str(&first).unwrap();
    assert_eq!(v["q"].as_array().unwrap().len(), 8, "{first}");
    // 12 MiB of a configuration's text with no newline in it, from another thread.
    let writer = std::thread::spawn(move || {
        let chunk = "0, ".repeat(1 << 14);
        (0..256).all(|_| stdin.write_all(chunk.as_bytes()).is_ok())
    });
    let status = child.wait().unwrap();
    let mut stderr = String::new();
    child
        .stderr
        .take()
        .unwrap()
        .read_to_string(&mut stderr)
        .unwrap();
    assert!(!status.success());
    assert!(
        stderr.contains("<stdin>:2: a line longer than 65536 bytes"),
        "{stderr}"
    );
    assert!(
        !writer.join().unwrap(),
        "the whole endless line was read before the error"
    );
}

#[test]
fn fk_batch_names_a_line_that_is_not_utf8() {
    let mut child = spawn(&["robot", "fk", "--q-file", "-"]);
    let mut stdin = child.stdin.take().unwrap();
    stdin
        .write_all(b"ready\n\n0, 0, \xff\xfe\nready\n")
        .unwrap();
    drop(stdin);
    let out = child.wait_with_output().unwrap();
    assert!(!out.status.success());
    assert_eq!(String::from_utf8(out.stdout).unwrap().lines().count(), 1);
    let stderr = String::from_utf8(out.stderr).unwrap();
    assert!(
        stderr.contains("<stdin>:3: not UTF-8 text (byte 7)"),
        "{stderr}"
    );
}

#[test]
fn jacobian_json_has_six_rows_of_n() {
    let v = stdout_json(&astra(
        &[
            "robot",
            "jacobian",
            "--q",
            "ready",
            "--frame",
            "panda_hand_tcp",
            "--json",
        ],
        None,
    ));
    assert_eq!(v["frame"], "panda_hand_tcp");
    let j = v["jacobian"].as_array().unwrap();
    assert_eq!(j.len(), 6);
    assert!(j.iter().all(|r| r.as_array().unwrap().len() == 8));
    // Joint 1 rotates about world z: wz column 0 is 1; the finger does not move the TCP.
    assert!((j[5][0].as_f64().unwrap() - 1.0).abs() < 1e-12);
    assert!((0..6).all(|r| j[r][7].as_f64().unwrap() == 0.0));
}

#[test]
fn info_lists_joints_limits_chain_and_configurations() {
    let v = stdout_json(&astra(&["robot", "info", "--json"], None));
    assert_eq!(v["name"], "panda");
    assert_eq!(v["joints"].as_array().unwrap().len(), 12);
    assert_eq!(v["joints"][0]["limits"]["jerk"].as_f64().unwrap(), 7500.0);
    assert_eq!(
        v["chain"]["configuration_indices"]
            .as_array()
            .unwrap()
            .len(),
        7
    );
    assert!(v["configurations"]["ready"].is_array());
    let text = astra(&["robot", "info"], None);
    assert!(text.status.success());
    let text = String::from_utf8(text.stdout).unwrap();
    assert!(
        text.contains("panda_joint4")
            && text.contains("-3.0718")
            && text.contains("named configurations")
    );
}

#[test]
fn other_urdfs_work_without_a_sidecar() {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("cli_other_urdf");
    std::fs::create_dir_all(&dir).unwrap();
    let urdf = dir.join("planar.urdf");
    std::fs::write(
        &urdf,
        r#"<robot name="planar">
          <link name="base"/><link name="l1"/><link name="l2"/><link name="tip"/>
          <joint name="a" type="revolute"><parent link="base"/><child link="l1"/><axis xyz="0 0 1"/>
            <limit lower="0.5" upper="2" effort="1" velocity="1"/></joint>
          <joint name="b" type="revolute"><parent link="l1"/><child link="l2"/><origin xyz="1 0 0"/>
            <axis xyz="0 0 1"/><limit lower="-2" upper="2" effort="1" velocity="1"/></joint>
          <joint name="t" type="fixed"><parent link="l2"/><child link="tip"/><origin xyz="1 0 0"/></joint>
        </robot>"#,
    )
    .unwrap();
    let u = urdf.to_str().unwrap();
    // a = π/2, b = 0: the 2 m arm points along +y.
    let v = stdout_json(&astra(
        &[
            "robot",
            "fk",
            "--urdf",
            u,
            "--q",
            "1.5707963267948966,0",
            "--frames",
            "tip",
            "--json",
        ],
        None,
    ));
    let p = vec3(&v["frames"]["tip"]["position"]);
    assert!((p[0]).abs() < 1e-12 && (p[1] - 2.0).abs() < 1e-12, "{p:?}");
    let v = stdout_json(&astra(
        &["robot", "fk", "--urdf", u, "--q", "1.0", "--json"],
        None,
    ));
    assert_eq!(v["q"][1].as_f64().unwrap(), 0.0);
    let info = stdout_json(&astra(&["robot", "info", "--urdf", u, "--json"], None));
    assert_eq!(info["configuration_joints"].as_array().unwrap().len(), 2);
}

#[test]
fn errors_exit_nonzero_with_one_line() {
    let cases: [&[&str]; 6] = [
        &["robot", "fk", "--q", "bogus"],
        &["robot", "fk", "--q", "1,2,3,4,5,6,7,8,9"],
        &["robot", "fk", "--q", "ready", "--frames", "nope"],
        &["robot", "info", "--urdf", "/no/such.urdf"],
        &[
            "robot",
            "jacobian",
            "--q",
            "0,nan",
            "--frame",
            "panda_hand_tcp",
        ],
        &["robot", "fk", "--q-file", "/no/such/file"],
    ];
    for args in cases {
        let out = astra(args, None);
        assert!(!out.status.success(), "{args:?} should fail");
        let stderr = String::from_utf8(out.stderr).unwrap();
        assert!(stderr.starts_with("error: "), "{args:?}: {stderr}");
        assert_eq!(stderr.trim_end().lines().count(), 1, "{args:?}: {stderr}");
        assert!(out.stdout.is_empty());
    }
}

#[test]
fn ik_round_trips_through_fk() {
    // The TCP pose of a configuration, solved back from `ready`, and checked with fk.
    let fk = stdout_json(&astra(
        &[
            "robot",
            "fk",
            "--q",
            "0.4,-0.3,0.2,-2.0,0.1,1.9,0.5",
            "--frames",
            "panda_hand_tcp",
            "--json",
        ],
        None,
    ));
    let pose = &fk["frames"]["panda_hand_tcp"];
    let p = vec3(&pose["position"]);
    let quat: Vec<f64> = pose["quaternion_xyzw"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    let arg = format!(
        "{},{},{},{},{},{},{}",
        p[0], p[1], p[2], quat[0], quat[1], quat[2], quat[3]
    );
    let ik = stdout_json(&astra(&["robot", "ik", "--pose", &arg, "--json"], None));
    assert_eq!(ik["ok"], true);
    assert!(ik["position_error"].as_f64().unwrap() <= 1e-5);
    assert!(ik["rotation_error"].as_f64().unwrap() <= 1e-4);
    let q: Vec<String> = ik["q"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap().to_string())
        .collect();
    let back = stdout_json(&astra(
        &[
            "robot",
            "fk",
            "--q",
            &q.join(","),
            "--frames",
            "panda_hand_tcp",
            "--json",
        ],
        None,
    ));
    let p2 = vec3(&back["frames"]["panda_hand_tcp"]["position"]);
    for k in 0..3 {
        assert!((p[k] - p2[k]).abs() < 2e-5);
    }
}

#[test]
fn ik_batch_reports_failures_and_goes_on_until_a_malformed_line() {
    let input = concat!(
        "{\"position\":[0.5,0.0,0.4],\"quaternion_xyzw\":[1,0,0,0]}\n",
        "{\"position\":[3.0,0.0,0.0],\"quaternion_xyzw\":[0,0,0,1]}\n",
        "\n",
        "{\"position\":[0.4,0.2,0.3],\"quaternion_xyzw\":[1,0,0,0]}\n",
        "{\"position\":[0.4,0.2]}\n",
        "{\"position\":[0.4,0.2,0.3],\"quaternion_xyzw\":[1,0,0,0]}\n",
    );
    let out = astra(&["robot", "ik", "--pose-file", "-"], Some(input));
    assert!(!out.status.success());
    let lines: Vec<Value> = String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 3);
    assert_eq!(lines[0]["ok"], true);
    assert_eq!(lines[1]["ok"], false);
    assert!(lines[1]["reason"].as_str().unwrap().contains("reach"));
    assert_eq!(lines[2]["ok"], true);
    for l in &lines {
        for key in [
            "q",
            "position_error",
            "rotation_error",
            "iterations",
            "time_s",
            "reason",
        ] {
            assert!(l.get(key).is_some(), "{key} missing in {l}");
        }
    }
    let err = String::from_utf8(out.stderr).unwrap();
    assert!(err.contains("<stdin>:5"), "{err}");
}

#[test]
fn ik_with_a_scene_refuses_colliding_solutions() {
    let scene = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/scenes/tabletop.toml");
    let out = astra(
        &[
            "robot",
            "ik",
            "--pose",
            "0.3,-0.1,-0.01,1,0,0,0",
            "--scene",
            scene.to_str().unwrap(),
        ],
        None,
    );
    assert!(!out.status.success());
    let err = String::from_utf8(out.stderr).unwrap();
    assert!(err.contains("only colliding solutions"), "{err}");
    let bad = astra(&["robot", "ik", "--pose", "0.3,nan,0.2,1,0,0,0"], None);
    assert!(!bad.status.success());
    assert!(String::from_utf8(bad.stderr).unwrap().contains("--pose"));
}
