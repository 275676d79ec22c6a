//! Inverse dynamics, gravity torques and the mass matrix of the built-in Panda against
//! Lagrange's equations: finite differences of the kinetic and potential energy, computed here
//! independently of the crate's dynamics from each link's geometric Jacobian
//! (`T = ½ Σ m |J_c q̇|² + ωᵀ I ω`, `V = −Σ m gᵀ c`); a pendulum against its closed form; the
//! hot path allocates nothing; bad input is a typed error.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use astra_robots::{
    DynamicsData, DynamicsError, GRAVITY, JacobianFrame, KinematicsData, KinematicsError, LinkId,
    LoadOptions, RobotModel, SidecarSource, frame_jacobian, gravity_torques, inverse_dynamics,
    kinetic_energy, mass_matrix, potential_energy,
};
use nalgebra::{DMatrix, DVector, Matrix6xX, Point3, Vector3};
use rand::{Rng, SeedableRng};

/// Random configurations inside the limits, velocities and accelerations (fixed seed).
fn states(n: usize, seed: u64) -> Vec<(Vec<f64>, Vec<f64>, Vec<f64>)> {
    let panda = astra_robots::panda();
    let (lo, hi) = panda.position_limits();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    (0..n)
        .map(|_| {
            let q = (0..panda.nq())
                .map(|i| rng.random_range(lo[i]..=hi[i]))
                .collect();
            let qd = (0..panda.nq())
                .map(|_| rng.random_range(-1.5..=1.5))
                .collect();
            let qdd = (0..panda.nq())
                .map(|_| rng.random_range(-5.0..=5.0))
                .collect();
            (q, qd, qdd)
        })
        .collect()
}

/// The reference energies from per-link Jacobians (no code of the dynamics module).
struct Reference {
    kin: KinematicsData,
    jac: Matrix6xX<f64>,
}

impl Reference {
    fn new(model: &RobotModel) -> Self {
        Self {
            kin: KinematicsData::new(model),
            jac: Matrix6xX::zeros(model.nq()),
        }
    }

    /// `(Σ ½ m v_c² + ½ ωᵀ I ω, −Σ m gᵀ c)`.
    fn energies(&mut self, model: &RobotModel, q: &[f64], qd: &[f64]) -> (f64, f64) {
        let (mut t, mut v) = (0.0, 0.0);
        let qd = DVector::from_column_slice(qd);
        for (l, link) in model.links().iter().enumerate() {
            let Some(i) = link.inertial else { continue };
            let x = frame_jacobian(
                model,
                &mut self.kin,
                q,
                LinkId(l),
                JacobianFrame::WorldAligned,
                &mut self.jac,
            )
            .unwrap();
            let c = x * Point3::from(i.origin.translation.vector);
            v -= i.mass * GRAVITY.dot(&c.coords);
            let twist = &self.jac * &qd;
            let w = Vector3::new(twist[3], twist[4], twist[5]);
            let v_o = Vector3::new(twist[0], twist[1], twist[2]);
            let v_c = v_o + w.cross(&(c.coords - x.translation.vector));
            let rot = x.rotation * i.origin.rotation;
            let inertia = rot.matrix() * i.inertia * rot.matrix().transpose();
            t += 0.5 * (i.mass * v_c.norm_squared() + w.dot(&(inertia * w)));
        }
        (t, v)
    }
}

fn shifted(q: &[f64], i: usize, h: f64) -> Vec<f64> {
    let mut q = q.to_vec();
    q[i] += h;
    q
}

fn along(q: &[f64], v: &[f64], h: f64) -> Vec<f64> {
    q.iter().zip(v).map(|(a, b)| a + h * b).collect()
}

fn max_abs_diff(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

const H: f64 = 1e-5;

#[test]
fn gravity_torques_are_the_gradient_of_the_potential_energy() {
    let panda = astra_robots::panda();
    let (mut data, mut reference) = (DynamicsData::new(&panda), Reference::new(&panda));
    let zeros = vec![0.0; panda.nq()];
    let mut tau = vec![0.0; panda.nq()];
    let mut largest = 0.0f64;
    for (q, _, _) in states(50, 1) {
        gravity_torques(&panda, &mut data, &q, &GRAVITY, &mut tau).unwrap();
        let grad: Vec<f64> = (0..panda.nq())
            .map(|i| {
                let up = reference.energies(&panda, &shifted(&q, i, H), &zeros).1;
                let down = reference.energies(&panda, &shifted(&q, i, -H), &zeros).1;
                (up - down) / (2.0 * H)
            })
            .collect();
        let err = max_abs_diff(&tau, &grad);
        assert!(err < 1e-6, "q {q:?}: τ_g {tau:?} against ∂V/∂q {grad:?}");
        largest = largest.max(tau.iter().fold(0.0, |m, t| m.max(t.abs())));
        // The crate's own potential energy is the reference's.
        let v = potential_energy(&panda, &mut data, &q, &GRAVITY).unwrap();
        assert!((v - reference.energies(&panda, &q, &zeros).1).abs() < 1e-12);
    }
    // Not a vacuous match: the arm's weight loads the joints by tens of N·m.
    assert!(largest > 10.0, "largest gravity torque {largest}");
}

#[test]
fn the_mass_matrix_gives_the_kinetic_energy_and_is_symmetric_positive_definite() {
    let panda = astra_robots::panda();
    let (mut data, mut reference) = (DynamicsData::new(&panda), Reference::new(&panda));
    let n = panda.nq();
    let mut m = DMatrix::zeros(n, n);
    for (q, qd, _) in states(50, 2) {
        mass_matrix(&panda, &mut data, &q, &mut m).unwrap();
        let asym = (&m - m.transpose()).abs().max();
        assert!(asym < 1e-12, "M − Mᵀ up to {asym}");
        assert!(
            m.clone().cholesky().is_some(),
            "M not positive definite at {q:?}"
        );
        let v = DVector::from_column_slice(&qd);
        let t_m = 0.5 * v.dot(&(&m * &v));
        let (t_ref, _) = reference.energies(&panda, &q, &qd);
        assert!(
            (t_m - t_ref).abs() < 1e-12 * (1.0 + t_ref),
            "½ q̇ᵀ M q̇ = {t_m}, T = {t_ref}"
        );
        let t = kinetic_energy(&panda, &mut data, &q, &qd).unwrap();
        assert!(
            (t - t_ref).abs() < 1e-12 * (1.0 + t_ref),
            "{t} against {t_ref}"
        );
    }
}

#[test]
fn the_velocity_terms_follow_lagranges_equations() {
    // With no gravity and q̈ = 0, τ = C(q, q̇) q̇ = d/dt(∂T/∂q̇) − ∂T/∂q = Ṁ q̇ − ∂T/∂q, Ṁ by a
    // central difference of M along q̇ and ∂T/∂q of the reference energy.
    let panda = astra_robots::panda();
    let (mut data, mut reference) = (DynamicsData::new(&panda), Reference::new(&panda));
    let n = panda.nq();
    let (mut m_up, mut m_down) = (DMatrix::zeros(n, n), DMatrix::zeros(n, n));
    let (zeros, mut tau) = (vec![0.0; n], vec![0.0; n]);
    let mut largest = 0.0f64;
    for (q, qd, _) in states(30, 3) {
        inverse_dynamics(
            &panda,
            &mut data,
            &q,
            &qd,
            &zeros,
            &Vector3::zeros(),
            &mut tau,
        )
        .unwrap();
        mass_matrix(&panda, &mut data, &along(&q, &qd, H), &mut m_up).unwrap();
        mass_matrix(&panda, &mut data, &along(&q, &qd, -H), &mut m_down).unwrap();
        let v = DVector::from_column_slice(&qd);
        let m_dot_qd = (&m_up - &m_down) * &v / (2.0 * H);
        let lagrange: Vec<f64> = (0..n)
            .map(|i| {
                let up = reference.energies(&panda, &shifted(&q, i, H), &qd).0;
                let down = reference.energies(&panda, &shifted(&q, i, -H), &qd).0;
                m_dot_qd[i] - (up - down) / (2.0 * H)
            })
            .collect();
        let err = max_abs_diff(&tau, &lagrange);
        assert!(err < 1e-6, "C q̇ {tau:?} against Lagrange {lagrange:?}");
        largest = largest.max(tau.iter().fold(0.0, |m, t| m.max(t.abs())));
    }
    assert!(largest > 0.5, "largest velocity torque {largest}");
}

#[test]
fn inverse_dynamics_is_the_sum_of_its_terms() {
    // τ(q, q̇, q̈, g) = M(q) q̈ + τ(q, q̇, 0, 0) + g(q).
    let panda = astra_robots::panda();
    let mut data = DynamicsData::new(&panda);
    let n = panda.nq();
    let mut m = DMatrix::zeros(n, n);
    let (mut tau, mut c, mut g) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
    let zeros = vec![0.0; n];
    for (q, qd, qdd) in states(30, 4) {
        inverse_dynamics(&panda, &mut data, &q, &qd, &qdd, &GRAVITY, &mut tau).unwrap();
        inverse_dynamics(
            &panda,
            &mut data,
            &q,
            &qd,
            &zeros,
            &Vector3::zeros(),
            &mut c,
        )
        .unwrap();
        gravity_torques(&panda, &mut data, &q, &GRAVITY, &mut g).unwrap();
        mass_matrix(&panda, &mut data, &q, &mut m).unwrap();
        let mq = &m * DVector::from_column_slice(&qdd);
        let sum: Vec<f64> = (0..n).map(|i| mq[i] + c[i] + g[i]).collect();
        assert!(max_abs_diff(&tau, &sum) < 1e-9, "{tau:?} against {sum:?}");
    }
}

/// A 1 kg point-like bob on a massless 0.5 m rod, hinged about y at 1 m height, and a 0.2 kg
/// slider along the rod (prismatic) that a mimic joint drives at twice the hinge's rate.
const PENDULUM: &str = r#"<robot name="pendulum">
  <link name="base"/>
  <link name="arm">
    <inertial><origin xyz="0.5 0 0"/><mass value="1"/>
      <inertia ixx="1e-9" ixy="0" ixz="0" iyy="1e-9" iyz="0" izz="1e-9"/></inertial>
  </link>
  <link name="slider">
    <inertial><origin xyz="0 0 0"/><mass value="0.2"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial>
  </link>
  <joint name="hinge" type="revolute">
    <parent link="base"/><child link="arm"/><origin xyz="0 0 1"/><axis xyz="0 1 0"/>
    <limit lower="-3" upper="3" effort="100" velocity="10"/>
  </joint>
  <joint name="slide" type="prismatic">
    <parent link="arm"/><child link="slider"/><origin xyz="0.1 0 0"/><axis xyz="1 0 0"/>
    <limit lower="-3" upper="3" effort="100" velocity="10"/>
    <mimic joint="hinge" multiplier="0.25" offset="0"/>
  </joint>
</robot>"#;

#[test]
fn a_pendulum_with_a_mimic_slider_matches_its_closed_form() {
    let options = LoadOptions {
        sidecar: SidecarSource::None,
        ..LoadOptions::default()
    };
    let model = RobotModel::from_urdf_str(PENDULUM, None, &options).unwrap();
    assert_eq!(model.nq(), 1);
    let mut data = DynamicsData::new(&model);
    let mut tau = [0.0];
    // The hinge turns about +y: at angle θ the rod points along (cos θ, 0, −sin θ). The bob
    // (1 kg at 0.5 m) and the slider (0.2 kg at s = 0.1 + θ/4) both lie on the rod.
    for &(th, w, a) in &[
        (0.3, 0.0, 0.0),
        (-1.1, 0.7, 0.0),
        (0.8, -1.3, 2.5),
        (2.0, 0.4, -1.0),
    ] {
        inverse_dynamics(&model, &mut data, &[th], &[w], &[a], &GRAVITY, &mut tau).unwrap();
        let g = 9.81;
        let s = 0.1 + th / 4.0;
        let (sd, sdd) = (w / 4.0, a / 4.0);
        // Lagrangian of the two point masses in polar form (r, θ) with r(θ) given:
        // T = ½ m (ṙ² + r² θ̇²), V = −m g r sin θ (height 1 − r sin θ, up to a constant).
        // d/dt ∂L/∂θ̇ − ∂L/∂θ along the constraint, for the bob (r = 0.5, fixed) and the
        // slider (r = s(θ), ṙ = θ̇/4).
        let bob = 1.0 * 0.25 * a - 1.0 * g * 0.5 * th.cos();
        // Slider: generalised force on θ = m (r̈ − r θ̇²) r' + m (r² θ̈ + 2 r ṙ θ̇) + ∂V/∂θ,
        // with r' = ∂r/∂θ = 1/4 and ∂V/∂θ = −m g (r' sin θ + r cos θ).
        let m = 0.2;
        let slider = m * (sdd - s * w * w) * 0.25 + m * (s * s * a + 2.0 * s * sd * w)
            - m * g * (0.25 * th.sin() + s * th.cos());
        let expected = bob + slider;
        assert!(
            (tau[0] - expected).abs() < 1e-6,
            "θ {th}, θ̇ {w}, θ̈ {a}: τ {} against {expected}",
            tau[0]
        );
    }
}

#[test]
fn bad_input_is_a_typed_error() {
    let panda = astra_robots::panda();
    let mut data = DynamicsData::new(&panda);
    let n = panda.nq();
    let q = panda.configuration("ready").unwrap().to_vec();
    let zeros = vec![0.0; n];
    let mut tau = vec![0.0; n];
    let mut nan = zeros.clone();
    nan[3] = f64::NAN;
    assert!(matches!(
        inverse_dynamics(&panda, &mut data, &q, &zeros[1..], &zeros, &GRAVITY, &mut tau),
        Err(DynamicsError::WrongDimension { what: "joint velocity", expected, got })
            if expected == n && got == n - 1
    ));
    assert!(matches!(
        inverse_dynamics(&panda, &mut data, &q, &zeros, &nan, &GRAVITY, &mut tau),
        Err(DynamicsError::NonFinite {
            what: "joint acceleration",
            index: 3,
            ..
        })
    ));
    assert!(matches!(
        inverse_dynamics(&panda, &mut data, &nan, &zeros, &zeros, &GRAVITY, &mut tau),
        Err(DynamicsError::Kinematics(KinematicsError::NonFinite {
            index: 3,
            ..
        }))
    ));
    assert!(matches!(
        gravity_torques(
            &panda,
            &mut data,
            &q,
            &Vector3::new(0.0, f64::INFINITY, 0.0),
            &mut tau
        ),
        Err(DynamicsError::NonFinite {
            what: "gravity",
            index: 1,
            ..
        })
    ));
    assert!(matches!(
        gravity_torques(&panda, &mut data, &q, &GRAVITY, &mut tau[..2]),
        Err(DynamicsError::WrongDimension {
            what: "torque output",
            ..
        })
    ));
    assert!(matches!(
        mass_matrix(&panda, &mut data, &q, &mut DMatrix::zeros(n, n + 1)),
        Err(DynamicsError::WrongDimension {
            what: "mass matrix output",
            ..
        })
    ));
    let other = RobotModel::from_urdf_str(
        PENDULUM,
        None,
        &LoadOptions {
            sidecar: SidecarSource::None,
            ..LoadOptions::default()
        },
    )
    .unwrap();
    let mut small = DynamicsData::new(&other);
    assert!(matches!(
        gravity_torques(&panda, &mut small, &q, &GRAVITY, &mut tau),
        Err(DynamicsError::Kinematics(
            KinematicsError::DataMismatch { .. }
        ))
    ));
    // The messages name the argument.
    let e = inverse_dynamics(&panda, &mut data, &q, &nan, &zeros, &GRAVITY, &mut tau).unwrap_err();
    assert!(e.to_string().contains("joint velocity value 3"), "{e}");
}

struct Counting;

thread_local! {
    /// Allocations of this thread while counting is on.
    static COUNT: Cell<Option<u64>> = const { Cell::new(None) };
}

fn counted() {
    let _ = COUNT.try_with(|c| {
        if let Some(n) = c.get() {
            c.set(Some(n + 1));
        }
    });
}

// SAFETY: every call is forwarded to the system allocator with the same layout; the counter
// is only a statistic.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        counted();
        // SAFETY: the caller's layout, unchanged.
        unsafe { System.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        counted();
        // SAFETY: the caller's layout, unchanged.
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        counted();
        // SAFETY: the caller's pointer and layout, unchanged.
        unsafe { System.realloc(ptr, layout, new_size) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: the caller's pointer and layout, unchanged.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static ALLOCATOR: Counting = Counting;

#[test]
fn the_dynamics_queries_allocate_nothing() {
    let panda = astra_robots::panda();
    let mut data = DynamicsData::new(&panda);
    let n = panda.nq();
    let mut m = DMatrix::zeros(n, n);
    let mut tau = vec![0.0; n];
    let all = states(20, 5);
    COUNT.with(|c| c.set(Some(0)));
    for (q, qd, qdd) in &all {
        inverse_dynamics(&panda, &mut data, q, qd, qdd, &GRAVITY, &mut tau).unwrap();
        gravity_torques(&panda, &mut data, q, &GRAVITY, &mut tau).unwrap();
        mass_matrix(&panda, &mut data, q, &mut m).unwrap();
        kinetic_energy(&panda, &mut data, q, qd).unwrap();
        potential_energy(&panda, &mut data, q, &GRAVITY).unwrap();
    }
    let count = COUNT.with(|c| c.replace(None)).unwrap_or(0);
    assert_eq!(count, 0, "allocations in 100 dynamics queries");
}
