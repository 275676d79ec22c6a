//! The scripted expert: a privileged policy that knows every object's kind and pose, grasps
//! the target from above and places it in the container, noticing failed grasps and
//! regrasping.
//!
//! Keyposes, in order: pre-grasp (12 cm above the grasp, hand open), grasp (down to it), close,
//! lift (to 25 cm), over the container, lower (the object's bottom 2 cm over the rim), open,
//! retreat (up 10 cm). The grasp: the TCP pointing down, the fingers closing across the
//! object's shorter horizontal side (for objects whose catalogue `grasp` is `short_axis`) or at
//! the hand's current yaw (`any`), of the two opposite yaws the one nearer the hand's; at the
//! object's centre height, raised so the pads stay within 2.5 cm of its top and at least 1 cm
//! over the table. After `close` it checks the gripper's grasp status, after every later
//! keypose that the target is still in the hand; on a failure it goes back to the pre-grasp
//! above wherever the target now is (a regrasp). [`ExpertOptions::grasp_noise`] perturbs each
//! grasp (position and yaw) so demonstrations contain failures and recoveries.

use nalgebra::{IsometryMatrix3, Matrix3, Rotation3, Translation3, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr_normal::normal;

use crate::action::{Gripper, Keypose};
use crate::catalogue::{Catalogue, GraspKind};
use crate::episode::{Observation, Policy, StepRecord};

/// Noise and heights of the expert.
#[derive(Debug, Clone, PartialEq)]
pub struct ExpertOptions {
    /// Standard deviation of the grasp position in the table plane (m) and of its yaw (rad).
    pub grasp_noise: (f64, f64),
    /// Seed of the noise.
    pub seed: u64,
    /// Height of the pre-grasp above the grasp (m).
    pub pregrasp_height: f64,
    /// TCP height when carrying (m).
    pub carry_height: f64,
    /// Injected failures: this many first grasps are moved sideways (along the pads' width)
    /// until the pads clear the object by 1.2 cm, so they close on nothing. Measures
    /// recovery: the expert must notice and regrasp.
    pub miss_first: usize,
}

impl Default for ExpertOptions {
    fn default() -> Self {
        Self {
            grasp_noise: (0.0, 0.0),
            seed: 0,
            pregrasp_height: 0.12,
            carry_height: 0.25,
            miss_first: 0,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Stage {
    PreGrasp,
    Grasp,
    Close,
    Lift,
    Over,
    Lower,
    Release,
    Retreat,
}

/// The scripted expert.
#[derive(Debug, Clone)]
pub struct Expert {
    catalogue: Catalogue,
    options: ExpertOptions,
    rng: ChaCha8Rng,
    target: Option<String>,
    container: Option<String>,
    stage: Option<Stage>,
    grasp: Option<IsometryMatrix3<f64>>,
    /// The TCP's height above the object's bottom at the grasp.
    grasp_height: f64,
    /// Grasps planned so far.
    grasps_planned: usize,
}

impl Expert {
    /// An expert over `catalogue`.
    pub fn new(catalogue: Catalogue, options: ExpertOptions) -> Self {
        let rng = ChaCha8Rng::seed_from_u64(options.seed);
        Self {
            catalogue,
            options,
            rng,
            target: None,
            container: None,
            stage: None,
            grasp: None,
            grasp_height: 0.0,
            grasps_planned: 0,
        }
    }

    /// The grasp pose of the target as observed now (with this grasp's noise).
    fn plan_grasp(&mut self, obs: &Observation) -> Result<IsometryMatrix3<f64>, String> {
        let name = self.target.as_deref().ok_or("no target")?;
        let o = obs
            .object(name)
            .ok_or_else(|| format!("{name} is not observed"))?;
        let kind = self
            .catalogue
            .object(&o.kind)
            .ok_or_else(|| format!("{} is not in the catalogue", o.kind))?;
        let body = kind.body("probe", &o.color, o.size, [0.0; 3], 0.0)?;
        let local = body.shape.compute_local_aabb();
        let half = Vector3::new(
            (local.maxs.x - local.mins.x) as f64 / 2.0,
            (local.maxs.y - local.mins.y) as f64 / 2.0,
            (local.maxs.z - local.mins.z) as f64 / 2.0,
        );
        let r = o.pose.rotation.matrix();
        // World-frame extent of the object (its bounding box turned with it).
        let top_offset: f64 = (0..3).map(|i| r[(2, i)].abs() * half[i]).sum();
        let centre = o.pose.translation.vector;
        let (top, bottom) = (centre.z + top_offset, centre.z - top_offset);
        // Closing direction: across the shorter of the two most horizontal body axes, or the
        // hand's current closing axis.
        let current_y = obs.tcp.rotation.matrix().column(1).into_owned();
        let mut dir = match kind.grasp {
            GraspKind::ShortAxis => {
                let mut axes: Vec<usize> = (0..3).collect();
                axes.sort_by(|a, b| r[(2, *a)].abs().total_cmp(&r[(2, *b)].abs()));
                let (a, b) = (axes[0], axes[1]);
                let short = if half[a] <= half[b] { a } else { b };
                let v = r.column(short).into_owned();
                Vector3::new(v.x, v.y, 0.0)
            }
            _ => Vector3::new(current_y.x, current_y.y, 0.0),
        };
        if dir.norm() < 1e-6 {
            dir = Vector3::y();
        }
        dir.normalize_mut();
        let (sigma_p, sigma_yaw) = self.options.grasp_noise;
        let yaw_noise = normal(&mut self.rng) * sigma_yaw;
        dir = Rotation3::from_axis_angle(&Vector3::z_axis(), yaw_noise) * dir;
        if dir.dot(&current_y) < 0.0 {
            dir = -dir;
        }
        let z_axis = Vector3::new(0.0, 0.0, -1.0);
        let x_axis = dir.cross(&z_axis);
        let rot = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x_axis, dir, z_axis]));
        let height = centre.z.max(top - 0.025).max(bottom + 0.01).max(0.01);
        self.grasp_height = height - bottom;
        let mut offset = Vector3::new(
            normal(&mut self.rng) * sigma_p,
            normal(&mut self.rng) * sigma_p,
            0.0,
        );
        if self.grasps_planned < self.options.miss_first {
            // Beside the object along the pads' width: its extent that way plus the pads'
            // half width (8.75 mm) and 1.2 cm.
            let reach: f64 = (0..3)
                .map(|i| r.column(i).dot(&x_axis).abs() * half[i])
                .sum();
            offset += x_axis * (reach + 0.00875 + 0.012);
        }
        self.grasps_planned += 1;
        Ok(IsometryMatrix3::from_parts(
            Translation3::from(Vector3::new(centre.x, centre.y, height) + offset),
            rot,
        ))
    }

    fn above(pose: &IsometryMatrix3<f64>, dz: f64) -> IsometryMatrix3<f64> {
        let mut p = *pose;
        p.translation.vector.z += dz;
        p
    }
}

/// Finds the object whose description occurs in the prompt (the longest, so "small red
/// apple" wins over "red apple").
fn find(obs: &Observation, prompt: &str, container: bool) -> Option<String> {
    let text = format!(" {} ", crate::language::words(prompt).join(" "));
    obs.objects
        .iter()
        .filter(|o| o.is_container == container)
        .filter(|o| text.contains(&format!(" {} ", o.words())))
        .max_by_key(|o| o.words().len())
        .map(|o| o.name.clone())
}

impl Policy for Expert {
    fn reset(&mut self, prompt: &str, observation: &Observation) {
        self.target = find(observation, prompt, false);
        self.container = find(observation, prompt, true);
        self.stage = None;
        self.grasp = None;
        self.grasps_planned = 0;
    }

    fn act(&mut self, _history: &[StepRecord], obs: &Observation) -> Result<Keypose, String> {
        let target = self
            .target
            .clone()
            .ok_or("the prompt names no observed object")?;
        let container = self
            .container
            .clone()
            .ok_or("the prompt names no observed container")?;
        let held = obs.held.as_deref() == Some(target.as_str());
        let next = match self.stage {
            None | Some(Stage::Retreat) => Stage::PreGrasp,
            Some(Stage::PreGrasp) => Stage::Grasp,
            Some(Stage::Grasp) => Stage::Close,
            Some(Stage::Close) if obs.grasped => Stage::Lift,
            Some(Stage::Lift) if held => Stage::Over,
            Some(Stage::Over) if held => Stage::Lower,
            Some(Stage::Lower) if held => Stage::Release,
            Some(Stage::Release) => Stage::Retreat,
            // The grasp failed or the target fell out: regrasp.
            Some(_) => Stage::PreGrasp,
        };
        // A pre-grasp after a grasp (or the target moved since): plan the grasp anew.
        if next == Stage::PreGrasp || self.grasp.is_none() {
            self.grasp = Some(self.plan_grasp(obs)?);
        }
        let grasp = self.grasp.ok_or("no grasp")?;
        let c = obs
            .object(&container)
            .ok_or_else(|| format!("{container} is not observed"))?;
        let interior = self
            .catalogue
            .container(&c.kind)
            .map(|k| k.interior())
            .ok_or_else(|| format!("{} is not in the catalogue", c.kind))?;
        let mut over = grasp;
        over.translation.vector = c.pose.translation.vector;
        over.translation.vector.z = self.options.carry_height;
        let (pose, gripper) = match next {
            Stage::PreGrasp => (
                Self::above(&grasp, self.options.pregrasp_height),
                Gripper::Open,
            ),
            Stage::Grasp => (grasp, Gripper::Open),
            Stage::Close => (grasp, Gripper::Close),
            Stage::Lift => {
                let mut p = grasp;
                p.translation.vector.z = self.options.carry_height;
                (p, Gripper::Close)
            }
            Stage::Over => (over, Gripper::Close),
            Stage::Lower => {
                let mut p = over;
                p.translation.vector.z =
                    c.pose.translation.vector.z + interior.rim() + self.grasp_height + 0.02;
                (p, Gripper::Close)
            }
            Stage::Release => (obs.tcp, Gripper::Open),
            Stage::Retreat => (Self::above(&obs.tcp, 0.1), Gripper::Open),
        };
        self.stage = Some(next);
        Ok(Keypose { pose, gripper })
    }
}

/// A standard normal draw (Box–Muller), so the expert needs no extra dependency.
mod rand_distr_normal {
    use rand::Rng;
    pub fn normal(rng: &mut impl Rng) -> f64 {
        let u1: f64 = rng.random_range(f64::EPSILON..1.0);
        let u2: f64 = rng.random_range(0.0..1.0);
        (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
    }
}
