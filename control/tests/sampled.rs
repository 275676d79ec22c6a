//! Trajectory files: read and written whole, bad files refused by name, problems found.

use astra_control::Scene;
use astra_control::sampled::{ProblemKind, SampledError, SampledTrajectory};
use astra_control::trajectory::{JointState, LimitKind, TrajectoryGenerator};

fn planned() -> SampledTrajectory {
    let panda = astra_robots::panda();
    let ready = panda.configuration("ready").unwrap().to_vec();
    let mut goal = ready.clone();
    goal[0] += 0.5;
    goal[3] += 0.2;
    let mut generator = TrajectoryGenerator::new(&panda, 1.0).unwrap();
    let traj = generator
        .state_to_state(&JointState::at_rest(&ready), &JointState::at_rest(&goal))
        .unwrap();
    SampledTrajectory::from_trajectory(&panda, &traj, 0.002, 0.0)
}

#[test]
fn files_round_trip_and_bad_ones_are_named() {
    let panda = astra_robots::panda();
    let file = planned();
    let dir = std::env::temp_dir().join(format!("astra-sampled-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("t.json");
    file.write(&path).unwrap();
    assert_eq!(SampledTrajectory::read(&path).unwrap(), file);
    assert!(
        file.check(&panda, &Scene::default(), 0.005)
            .unwrap()
            .is_empty()
    );

    let e = SampledTrajectory::from_json("{\"joint_names\": [\n 3]}", "bad.json").unwrap_err();
    assert!(matches!(&e, SampledError::Parse { .. }));
    let e = e.to_string();
    assert!(e.contains("bad.json") && e.contains("line 2"), "{e}");
    let unknown = file.to_json().replacen("{", "{\"speed\": 1,", 1);
    let e = SampledTrajectory::from_json(&unknown, "u.json")
        .unwrap_err()
        .to_string();
    assert!(e.contains("speed"), "{e}");
    assert!(
        SampledTrajectory::read(&dir.join("none.json"))
            .unwrap_err()
            .to_string()
            .contains("none.json")
    );

    let mut names = file.clone();
    names.joint_names[0] = "elbow".into();
    assert!(
        names
            .validate(&panda)
            .unwrap_err()
            .to_string()
            .contains("elbow")
    );
    let mut back = file.clone();
    back.samples[3].t = back.samples[1].t;
    assert!(
        back.validate(&panda)
            .unwrap_err()
            .to_string()
            .contains("sample 3")
    );
    let mut nan = file.clone();
    nan.samples[2].qd[1] = f64::NAN;
    assert!(nan.check(&panda, &Scene::default(), 0.005).is_err());
    assert!(file.check(&panda, &Scene::default(), 0.0).is_err());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn limits_and_an_unfinished_end_are_found() {
    let panda = astra_robots::panda();
    let mut file = planned();
    let limit = panda.dof_limits(0).velocity;
    let k = file.samples.len() / 2;
    file.samples[k].qd[0] = 1.5 * limit;
    file.samples.truncate(file.samples.len() - 20);
    let problems = file.check(&panda, &Scene::default(), 0.005).unwrap();
    let at_k: Vec<_> = problems
        .iter()
        .filter(|p| p.kind == ProblemKind::Limit(LimitKind::Velocity))
        .collect();
    assert_eq!(at_k.len(), 1, "{problems:?}");
    assert_eq!(at_k[0].t, file.samples[k].t);
    assert_eq!(at_k[0].joint.as_deref(), Some("panda_joint1"));
    assert_eq!(at_k[0].limit, Some(limit));
    assert_eq!(
        problems.last().map(|p| p.kind.clone()),
        Some(ProblemKind::NotAtRest)
    );
    // Times are in order.
    assert!(problems.windows(2).all(|w| w[0].t <= w[1].t));
}
