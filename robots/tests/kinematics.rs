//! Forward kinematics and Jacobians of the built-in Panda against the published references
//! (shared/franka-panda.md §1.1 DH table, §6 reference poses) and finite differences.

use std::f64::consts::{FRAC_PI_2, FRAC_PI_4, PI};

use astra_robots::{
    JacobianFrame, KinematicsData, RobotModel, forward_kinematics, frame_jacobian, frame_pose,
};
use nalgebra::{IsometryMatrix3, Matrix4, Matrix6xX, Rotation3, UnitQuaternion, Vector3};
use proptest::prelude::*;
use proptest::test_runner::{Config, RngSeed};

/// Craig (modified) DH: RotX(α) · TransX(a) · RotZ(θ) · TransZ(d).
fn mdh(a: f64, d: f64, alpha: f64, theta: f64) -> Matrix4<f64> {
    let (sa, ca) = alpha.sin_cos();
    let (st, ct) = theta.sin_cos();
    Matrix4::new(
        ct,
        -st,
        0.0,
        a, //
        st * ca,
        ct * ca,
        -sa,
        -d * sa, //
        st * sa,
        ct * sa,
        ca,
        d * ca, //
        0.0,
        0.0,
        0.0,
        1.0,
    )
}

/// The published DH chain: frames 1..7, flange, hand (flange · Rz(−π/4)), TCP (hand · Tz(0.1034)).
fn dh_frames(q: &[f64]) -> Vec<(&'static str, Matrix4<f64>)> {
    const TABLE: [(f64, f64, f64); 7] = [
        (0.0, 0.333, 0.0),
        (0.0, 0.0, -FRAC_PI_2),
        (0.0, 0.316, FRAC_PI_2),
        (0.0825, 0.0, FRAC_PI_2),
        (-0.0825, 0.384, -FRAC_PI_2),
        (0.0, 0.0, FRAC_PI_2),
        (0.088, 0.0, FRAC_PI_2),
    ];
    const NAMES: [&str; 7] = [
        "panda_link1",
        "panda_link2",
        "panda_link3",
        "panda_link4",
        "panda_link5",
        "panda_link6",
        "panda_link7",
    ];
    let mut t = Matrix4::identity();
    let mut out = Vec::new();
    for (i, (a, d, alpha)) in TABLE.iter().enumerate() {
        t *= mdh(*a, *d, *alpha, q[i]);
        out.push((NAMES[i], t));
    }
    let flange = t * mdh(0.0, 0.107, 0.0, 0.0);
    out.push(("panda_link8", flange));
    let hand = flange * Rotation3::from_axis_angle(&Vector3::z_axis(), -FRAC_PI_4).to_homogeneous();
    out.push(("panda_hand", hand));
    out.push((
        "panda_hand_tcp",
        hand * nalgebra::Translation3::new(0.0, 0.0, 0.1034).to_homogeneous(),
    ));
    out
}

fn full_q(model: &RobotModel, arm: &[f64]) -> Vec<f64> {
    model.complete_configuration(arm).unwrap()
}

fn max_abs_diff(a: &Matrix4<f64>, b: &Matrix4<f64>) -> f64 {
    (a - b).abs().max()
}

const ZEROS: [f64; 7] = [0.0; 7];
const READY: [f64; 7] = [
    0.0,
    -FRAC_PI_4,
    0.0,
    -3.0 * FRAC_PI_4,
    0.0,
    FRAC_PI_2,
    FRAC_PI_4,
];
const RANDOM: [f64; 7] = [
    -2.203022, -1.392211, 2.230750, -2.931498, 0.670859, 2.705771, 0.552939,
];

#[test]
fn urdf_fk_equals_dh_fk_at_the_reference_configurations() {
    let panda = astra_robots::panda();
    let mut data = KinematicsData::new(&panda);
    for arm in [ZEROS, READY, RANDOM] {
        let q = full_q(&panda, &arm);
        forward_kinematics(&panda, &mut data, &q).unwrap();
        for (name, t) in dh_frames(&arm) {
            let x = data.pose(panda.link_id(name).unwrap()).to_homogeneous();
            let d = max_abs_diff(&x, &t);
            assert!(d < 1e-9, "{name} at {arm:?}: max element difference {d:e}");
        }
    }
}

/// The §6 table, at the precision it is printed with (7 decimals for positions, 6 for
/// quaternions), and the exact values where the table gives them exactly.
#[test]
fn fk_matches_the_published_reference_poses() {
    let panda = astra_robots::panda();
    let mut data = KinematicsData::new(&panda);
    // (configuration, frame, position, quaternion xyzw)
    type Row<'a> = (&'a [f64; 7], &'a str, [f64; 3], [f64; 4]);
    let rows: [Row; 6] = [
        (
            &ZEROS,
            "panda_link8",
            [0.088, 0.0, 0.926],
            [1.0, 0.0, 0.0, 0.0],
        ),
        (
            &ZEROS,
            "panda_hand_tcp",
            [0.088, 0.0, 0.8226],
            [0.923880, 0.382683, 0.0, 0.0],
        ),
        (
            &READY,
            "panda_link8",
            [0.3068906, 0.0, 0.5902821],
            [0.923880, -0.382683, 0.0, 0.0],
        ),
        (
            &READY,
            "panda_hand_tcp",
            [0.3068906, 0.0, 0.4868821],
            [1.0, 0.0, 0.0, 0.0],
        ),
        (
            &RANDOM,
            "panda_link8",
            [0.120145, -0.256368, 0.140255],
            [0.619193, -0.512798, -0.131843, 0.579876],
        ),
        (
            &RANDOM,
            "panda_hand_tcp",
            [0.041768, -0.316639, 0.109987],
            [0.768299, -0.236809, -0.343716, 0.485281],
        ),
    ];
    for (arm, frame, p, qxyzw) in rows {
        let q = full_q(&panda, arm);
        forward_kinematics(&panda, &mut data, &q).unwrap();
        let x = data.pose(panda.link_id(frame).unwrap());
        // The random configuration is printed with 6 decimals: its rounding (≤ 5e-7 rad per
        // joint) moves the TCP by up to ~3e-6 m, so it gets a looser tolerance.
        let (pos_tol, rot_tol) = if arm == &RANDOM {
            (5e-6, 1e-5)
        } else {
            (6e-8, 2e-6)
        };
        let err = (x.translation.vector - Vector3::from(p)).norm();
        assert!(err < pos_tol, "{frame} at {arm:?}: position error {err:e}");
        let quat = UnitQuaternion::from_rotation_matrix(&x.rotation);
        let expected = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
            qxyzw[3], qxyzw[0], qxyzw[1], qxyzw[2],
        ));
        let angle = quat.angle_to(&expected);
        assert!(
            angle < rot_tol,
            "{frame} at {arm:?}: rotation error {angle:e} rad"
        );
    }
    // Exact values: flange at zeros, TCP straight down at ready (rotation diag(1, -1, -1)).
    forward_kinematics(&panda, &mut data, &full_q(&panda, &ZEROS)).unwrap();
    let flange = data.pose(panda.link_id("panda_link8").unwrap());
    assert!((flange.translation.vector - Vector3::new(0.088, 0.0, 0.926)).norm() < 1e-12);
    forward_kinematics(&panda, &mut data, &full_q(&panda, &READY)).unwrap();
    let tcp = data.pose(panda.link_id("panda_hand_tcp").unwrap());
    let r = tcp.rotation.matrix();
    let d = (r - nalgebra::Matrix3::from_diagonal(&Vector3::new(1.0, -1.0, -1.0)))
        .abs()
        .max();
    assert!(d < 1e-12, "ready TCP rotation off by {d:e}");
    assert!(tcp.translation.vector.y.abs() < 1e-12);
}

#[test]
fn named_configurations_are_the_published_ones() {
    let panda = astra_robots::panda();
    let ready = panda.configuration("ready").unwrap();
    assert_eq!(&ready[..7], &READY);
    assert_eq!(ready[7], 0.0);
    let extended = panda.configuration("extended").unwrap();
    assert_eq!(&extended[..7], &[0.0, 0.0, 0.0, -0.1, 0.0, PI, FRAC_PI_4]);
}

fn arm_strategy() -> impl Strategy<Value = Vec<f64>> {
    let panda = astra_robots::panda();
    let (lo, hi) = panda.position_limits();
    (0..panda.nq()).map(|i| lo[i]..=hi[i]).collect::<Vec<_>>()
}

fn config(cases: u32, seed: u64) -> Config {
    Config {
        cases,
        rng_seed: RngSeed::Fixed(seed),
        failure_persistence: None,
        ..Config::default()
    }
}

proptest! {
    #![proptest_config(config(1000, 0xA57A))]
    /// URDF FK equals DH FK on 1000 random in-limit configurations, every frame of the chain.
    #[test]
    fn urdf_fk_equals_dh_fk_on_random_configurations(q in arm_strategy()) {
        let panda = astra_robots::panda();
        let mut data = KinematicsData::new(&panda);
        forward_kinematics(&panda, &mut data, &q).unwrap();
        for (name, t) in dh_frames(&q[..7]) {
            let id = panda.link_id(name).unwrap();
            let d = max_abs_diff(&data.pose(id).to_homogeneous(), &t);
            prop_assert!(d < 1e-9, "{} differs by {:e}", name, d);
            // The single-frame path gives the same pose as full FK.
            let x = frame_pose(&panda, &mut data, &q, id).unwrap();
            prop_assert!(max_abs_diff(&x.to_homogeneous(), &t) < 1e-9);
        }
    }
}

/// The rotation vector of `R_b R_aᵀ` for a small rotation: vee((R − Rᵀ)/2), whose error
/// (θ³/6) is far below that of an acos-based logarithm at θ ≈ 1e-6.
fn angular_difference(b: &IsometryMatrix3<f64>, a: &IsometryMatrix3<f64>) -> Vector3<f64> {
    let r = (b.rotation * a.rotation.inverse()).into_inner();
    Vector3::new(
        r[(2, 1)] - r[(1, 2)],
        r[(0, 2)] - r[(2, 0)],
        r[(1, 0)] - r[(0, 1)],
    ) / 2.0
}

fn check_jacobian(model: &RobotModel, q: &[f64], frame: &str) -> Result<(), TestCaseError> {
    let mut data = KinematicsData::new(model);
    let id = model.link_id(frame).unwrap();
    let mut jw = Matrix6xX::zeros(model.nq());
    let mut jl = Matrix6xX::zeros(model.nq());
    let x = frame_jacobian(
        model,
        &mut data,
        q,
        id,
        JacobianFrame::WorldAligned,
        &mut jw,
    )
    .unwrap();
    frame_jacobian(model, &mut data, q, id, JacobianFrame::Local, &mut jl).unwrap();
    let h = 1e-6;
    for i in 0..model.nq() {
        let mut qp = q.to_vec();
        let mut qm = q.to_vec();
        qp[i] += h;
        qm[i] -= h;
        let xp = frame_pose(model, &mut data, &qp, id).unwrap();
        let xm = frame_pose(model, &mut data, &qm, id).unwrap();
        let v = (xp.translation.vector - xm.translation.vector) / (2.0 * h);
        let w = angular_difference(&xp, &xm) / (2.0 * h);
        for r in 0..3 {
            prop_assert!(
                (jw[(r, i)] - v[r]).abs() < 1e-6,
                "{frame} d v{r}/dq{i}: {} vs {}",
                jw[(r, i)],
                v[r]
            );
            prop_assert!(
                (jw[(r + 3, i)] - w[r]).abs() < 1e-6,
                "{frame} d w{r}/dq{i}: {} vs {}",
                jw[(r + 3, i)],
                w[r]
            );
        }
        // Local rows are the world-aligned rows in the frame's axes.
        let rt = x.rotation.inverse();
        let vl = rt * Vector3::new(jw[(0, i)], jw[(1, i)], jw[(2, i)]);
        let wl = rt * Vector3::new(jw[(3, i)], jw[(4, i)], jw[(5, i)]);
        for r in 0..3 {
            prop_assert!((jl[(r, i)] - vl[r]).abs() < 1e-12);
            prop_assert!((jl[(r + 3, i)] - wl[r]).abs() < 1e-12);
        }
    }
    Ok(())
}

proptest! {
    #![proptest_config(config(200, 0x1AC0))]
    /// The geometric Jacobian equals central finite differences of FK (1e-6), for the TCP, an
    /// intermediate link and the mimic-driven right finger (prismatic).
    #[test]
    fn jacobian_equals_central_finite_differences(q in arm_strategy()) {
        let panda = astra_robots::panda();
        for frame in ["panda_hand_tcp", "panda_link4", "panda_rightfinger", "panda_leftfinger"] {
            check_jacobian(&panda, &q, frame)?;
        }
    }
}

#[test]
fn jacobian_of_a_general_axis_robot_matches_finite_differences() {
    // Axes other than z, a negative axis, a continuous joint, a prismatic joint with a mimic
    // multiplier and offset.
    let urdf = r#"<robot name="odd">
      <link name="a"/><link name="b"/><link name="c"/><link name="d"/><link name="e"/>
      <joint name="j1" type="revolute"><parent link="a"/><child link="b"/>
        <origin xyz="0.1 0.2 0.3" rpy="0.3 -0.2 0.1"/><axis xyz="1 1 0"/>
        <limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
      <joint name="j2" type="continuous"><parent link="b"/><child link="c"/>
        <origin xyz="0 0.4 0" rpy="0 0 0"/><axis xyz="0 0 -1"/></joint>
      <joint name="j3" type="prismatic"><parent link="c"/><child link="d"/>
        <origin xyz="0.2 0 0" rpy="0 1 0"/><axis xyz="0 -1 0"/>
        <limit lower="0" upper="0.5" effort="1" velocity="1"/></joint>
      <joint name="j4" type="revolute"><parent link="d"/><child link="e"/>
        <origin xyz="0 0 0.1" rpy="0 0 0"/><axis xyz="0.2 -0.3 0.9"/>
        <limit lower="-3" upper="3" effort="1" velocity="1"/>
        <mimic joint="j1" multiplier="-0.5" offset="0.2"/></joint>
    </robot>"#;
    let model = RobotModel::from_urdf_str(urdf, None, &Default::default()).unwrap();
    assert_eq!(model.nq(), 3);
    for q in [[0.3, -1.2, 0.2], [-2.0, 2.5, 0.45], [0.0, 0.0, 0.0]] {
        for f in ["b", "c", "d", "e"] {
            check_jacobian(&model, &q, f).unwrap();
        }
    }
}

#[test]
fn kinematics_rejects_bad_configurations() {
    let panda = astra_robots::panda();
    let mut data = KinematicsData::new(&panda);
    assert!(matches!(
        forward_kinematics(&panda, &mut data, &[0.0; 3]),
        Err(astra_robots::KinematicsError::WrongDimension {
            expected: 8,
            got: 3
        })
    ));
    let mut q = panda.neutral_configuration();
    q[2] = f64::NAN;
    let err = forward_kinematics(&panda, &mut data, &q).unwrap_err();
    assert!(err.to_string().contains("panda_joint3"), "{err}");
    let mut wrong = Matrix6xX::zeros(3);
    let q = panda.neutral_configuration();
    assert!(
        frame_jacobian(
            &panda,
            &mut data,
            &q,
            panda.root(),
            JacobianFrame::Local,
            &mut wrong
        )
        .is_err()
    );
}

#[test]
fn fingers_open_symmetrically() {
    let panda = astra_robots::panda();
    let mut data = KinematicsData::new(&panda);
    let q = panda.configuration("ready_open").unwrap();
    forward_kinematics(&panda, &mut data, q).unwrap();
    let hand = *data.pose(panda.link_id("panda_hand").unwrap());
    let l = hand.inverse() * data.pose(panda.link_id("panda_leftfinger").unwrap());
    let r = hand.inverse() * data.pose(panda.link_id("panda_rightfinger").unwrap());
    assert!((l.translation.vector - Vector3::new(0.0, 0.04, 0.0584)).norm() < 1e-12);
    assert!((r.translation.vector - Vector3::new(0.0, -0.04, 0.0584)).norm() < 1e-12);
}
