//! The scripted expert: a privileged policy that knows every object's kind and pose, grasps
//! the target from above and places it in the container, noticing failed grasps and
//! regrasping.
//!
//! Keyposes, in order: pre-grasp (12 cm above the grasp, hand open), grasp (down to it), close,
//! lift (to 25 cm), over the container, lower (the object's bottom 2 cm over the rim), open,
//! retreat (up 10 cm). The grasp: the TCP pointing down, the fingers closing across the
//! object's shorter horizontal side (for objects whose catalogue `grasp` is `short_axis`; of a
//! square footprint, the side nearer the hand's yaw) or at the hand's current yaw (`any`), of
//! the two opposite yaws the one nearer the hand's; at the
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
use crate::episode::{ObjectObservation, Observation, Policy, StepRecord};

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

/// Two horizontal half extents within this fraction of each other make a square footprint,
/// which the expert closes across on whichever side is nearer the hand's yaw.
const SQUARE_TOLERANCE: f64 = 0.1;

/// What the expert's grasp is computed from.
#[derive(Debug, Clone)]
struct GraspGeometry {
    centre: Vector3<f64>,
    /// Horizontal closing direction (unit).
    dir: Vector3<f64>,
    top: f64,
    bottom: f64,
    /// Half extents of the target's local bounding box.
    half: Vector3<f64>,
    /// `R_WO` of the target.
    rotation: Matrix3<f64>,
}

impl GraspGeometry {
    /// The clean top-down grasp of object `o` (a catalogue kind) for the hand at `hand`:
    /// closing across its shorter horizontal side (`short_axis`; of a square footprint the side
    /// nearer the hand's yaw) or along the hand's own closing axis (`any`).
    fn of(
        catalogue: &Catalogue,
        o: &ObjectObservation,
        hand: &IsometryMatrix3<f64>,
    ) -> Result<GraspGeometry, String> {
        let kind = catalogue
            .object(&o.kind)
            .ok_or_else(|| format!("{} is not in the catalogue", o.kind))?;
        let body = kind.body_shaped("probe", &o.color, o.scale, o.stretch, [0.0; 3], 0.0)?;
        let local = body.shape.compute_local_aabb();
        let half = Vector3::new(
            (local.maxs.x - local.mins.x) as f64 / 2.0,
            (local.maxs.y - local.mins.y) as f64 / 2.0,
            (local.maxs.z - local.mins.z) as f64 / 2.0,
        );
        let r = o.pose.rotation.matrix();
        // World-frame height extent of the shape as it is turned (exact for a ball, which a
        // turned bounding box would make up to 73 % taller: a ball that rolled was grasped
        // too high and slipped out).
        let turned = IsometryMatrix3::from_parts(Translation3::identity(), o.pose.rotation);
        let extent = body
            .shape
            .compute_aabb(&astra_robots::geometry::to_parry_pose(&turned));
        let centre = o.pose.translation.vector;
        let (top, bottom) = (
            centre.z + extent.maxs.z as f64,
            centre.z + extent.mins.z as f64,
        );
        // Closing direction: across the shorter of the two most horizontal body axes, or the
        // hand's current closing axis.
        let current_y = hand.rotation.matrix().column(1).into_owned();
        let mut dir = match kind.grasp {
            GraspKind::ShortAxis => {
                let mut axes: Vec<usize> = (0..3).collect();
                axes.sort_by(|a, b| r[(2, *a)].abs().total_cmp(&r[(2, *b)].abs()));
                let (a, b) = (axes[0], axes[1]);
                let short = if (half[a] - half[b]).abs() <= SQUARE_TOLERANCE * half[a].max(half[b])
                {
                    // A square footprint (a cube, an upright capsule) closes across either
                    // side: the one nearer the hand's closing axis, so that the choice is the
                    // same from one observation to the next as the hand turns to it.
                    let along =
                        |i: usize| (r[(0, i)] * current_y.x + r[(1, i)] * current_y.y).abs();
                    if along(a) >= along(b) { a } else { b }
                } else if half[a] <= half[b] {
                    a
                } else {
                    b
                };
                let v = r.column(short).into_owned();
                Vector3::new(v.x, v.y, 0.0)
            }
            _ => Vector3::new(current_y.x, current_y.y, 0.0),
        };
        if dir.norm() < 1e-6 {
            dir = Vector3::y();
        }
        dir.normalize_mut();
        Ok(GraspGeometry {
            centre,
            dir,
            top,
            bottom,
            half,
            rotation: *r,
        })
    }

    /// The shift along the pads' width `x_axis` (unit) that puts a grasp beside the object:
    /// its extent that way plus the pads' half width (8.75 mm) and 1.2 cm.
    fn miss_offset(&self, x_axis: &Vector3<f64>) -> Vector3<f64> {
        let reach: f64 = (0..3)
            .map(|i| self.rotation.column(i).dot(x_axis).abs() * self.half[i])
            .sum();
        x_axis * (reach + 0.00875 + 0.012)
    }

    /// The grasp closing along `dir` (or its opposite, whichever is nearer the hand's closing
    /// axis `current_y`), at the centre's height raised so the pads stay within 2.5 cm of the
    /// top and 1 cm over the table; and the TCP's height above the target's bottom there.
    fn pose(&self, dir: Vector3<f64>, current_y: &Vector3<f64>) -> (IsometryMatrix3<f64>, f64) {
        let dir = if dir.dot(current_y) < 0.0 { -dir } else { dir };
        let z_axis = Vector3::new(0.0, 0.0, -1.0);
        let x_axis = dir.cross(&z_axis);
        let rot = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x_axis, dir, z_axis]));
        let height = self
            .centre
            .z
            .max(self.top - 0.025)
            .max(self.bottom + 0.01)
            .max(0.01);
        (
            IsometryMatrix3::from_parts(
                Translation3::from(Vector3::new(self.centre.x, self.centre.y, height)),
                rot,
            ),
            height - self.bottom,
        )
    }
}

/// The clean top-down grasp of object `o` for the hand at `hand`: the pose [`Expert`] would
/// close the hand at (across the object's shorter horizontal side, or at the hand's yaw for
/// round things; at its centre's height, raised so the pads stay within 2.5 cm of its top and
/// 1 cm over the table). `None` for containers and kinds the catalogue does not know; a kind
/// the expert does not grasp (`grasp = "none"`) gets the `any` grasp, at the hand's yaw.
pub fn clean_grasp(
    catalogue: &Catalogue,
    o: &ObjectObservation,
    hand: &IsometryMatrix3<f64>,
) -> Option<IsometryMatrix3<f64>> {
    if o.is_container {
        return None;
    }
    let g = GraspGeometry::of(catalogue, o, hand).ok()?;
    let current_y = hand.rotation.matrix().column(1).into_owned();
    Some(g.pose(g.dir, &current_y).0)
}

/// The yaw (rad, as [`crate::action::ActionSpace`] measures a keypose's: the third of its
/// `euler_angles`) of [`clean_grasp`]; containers, and kinds the catalogue does not know,
/// give the yaw of their own x axis. An object token feature
/// ([`crate::dataset::OBJECT_FEATURES`]): it makes the grasp's rotation a copy for the policy,
/// as the binned positions make its position one.
pub fn grasp_yaw(catalogue: &Catalogue, o: &ObjectObservation, hand: &IsometryMatrix3<f64>) -> f64 {
    grasp_features(catalogue, o, hand)[0]
}

/// The object-token features of `o` that the expert's grasp and release are computed from,
/// for the hand at `hand`: `[grasp_yaw, grasp_z, bottom_z]` (rad, m, m).
///
/// - A graspable object: the yaw ([`grasp_yaw`]) and height of its [`clean_grasp`], and the
///   lowest point of its bounding box as it lies. The expert closes at `grasp_z` and, carrying
///   it, lowers the hand until the object's bottom is 2 cm over the container's rim: to a TCP
///   height of the container's `grasp_z` + (TCP − object's `bottom_z`) + 2 cm.
/// - A container: the yaw of its x axis, the height of its rim (`grasp_z`) and of its floor's
///   top (`bottom_z`).
/// - A kind the catalogue does not know: the yaw of its x axis and its centre's height twice.
///
/// Perception-level facts (a bounding box and a pose), so that an object of a size or shape
/// the policy never saw still says where to close and how low to carry it.
pub fn grasp_features(
    catalogue: &Catalogue,
    o: &ObjectObservation,
    hand: &IsometryMatrix3<f64>,
) -> [f64; 3] {
    let x = o.pose.rotation.matrix().column(0);
    let own_yaw = x.y.atan2(x.x);
    let z = o.pose.translation.vector.z;
    if o.is_container {
        return match catalogue.container(&o.kind).map(|k| k.interior()) {
            Some(i) => {
                let at = |h: f64| {
                    o.pose
                        .transform_point(&nalgebra::Point3::new(0.0, 0.0, h))
                        .z
                };
                [own_yaw, at(i.rim()), at(i.floor())]
            }
            None => [own_yaw, z, z],
        };
    }
    match GraspGeometry::of(catalogue, o, hand) {
        Ok(g) => {
            let current_y = hand.rotation.matrix().column(1).into_owned();
            let (pose, _) = g.pose(g.dir, &current_y);
            [
                pose.rotation.euler_angles().2,
                pose.translation.vector.z,
                g.bottom,
            ]
        }
        Err(_) => [own_yaw, z, z],
    }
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

    /// The clean grasp of the target as observed now: the pose, its closing (pads') axis
    /// `x`, the target's extent along `x`, and the TCP's height above the target's bottom.
    fn grasp_geometry(&self, obs: &Observation) -> Result<GraspGeometry, String> {
        let name = self.target.as_deref().ok_or("no target")?;
        let o = obs
            .object(name)
            .ok_or_else(|| format!("{name} is not observed"))?;
        GraspGeometry::of(&self.catalogue, o, &obs.tcp)
    }

    /// The grasp pose of the target as observed now (with this grasp's noise).
    fn plan_grasp(&mut self, obs: &Observation) -> Result<IsometryMatrix3<f64>, String> {
        let g = self.grasp_geometry(obs)?;
        let current_y = obs.tcp.rotation.matrix().column(1).into_owned();
        let (sigma_p, sigma_yaw) = self.options.grasp_noise;
        let yaw_noise = normal(&mut self.rng) * sigma_yaw;
        let dir = Rotation3::from_axis_angle(&Vector3::z_axis(), yaw_noise) * g.dir;
        let mut offset = Vector3::new(
            normal(&mut self.rng) * sigma_p,
            normal(&mut self.rng) * sigma_p,
            0.0,
        );
        let (pose, height) = g.pose(dir, &current_y);
        self.grasp_height = height;
        if self.grasps_planned < self.options.miss_first {
            offset += g.miss_offset(&pose.rotation.matrix().column(0).into_owned());
        }
        self.grasps_planned += 1;
        let mut pose = pose;
        pose.translation.vector += offset;
        Ok(pose)
    }

    fn above(pose: &IsometryMatrix3<f64>, dz: f64) -> IsometryMatrix3<f64> {
        let mut p = *pose;
        p.translation.vector.z += dz;
        p
    }

    /// The expert's keypose for `obs`, inferred from what it sees alone (no stage memory, no
    /// noise): what [`Self::act`] would answer from a clean run in the same situation, for
    /// observations any actor reached (DAgger, DART). Needs [`Policy::reset`] first (the
    /// prompt names the target and the container).
    ///
    /// The stage is read off the observation:
    /// - the target in the hand (lifted, or grasped with its centre within 4 cm of the TCP):
    ///   more than 2 cm from over the container's centre: *lift* straight up to the carry
    ///   height, or, once there (within 3 cm), go *over* the container; over it: *lower*
    ///   until the object's bottom is 2 cm over the rim, then *release* where the hand is;
    /// - something else grasped: *release* it where the hand is;
    /// - the target inside the container's walls with the hand open and within 15 cm over
    ///   the rim: *retreat* 10 cm up;
    /// - the hand open and turned within 10° of the clean grasp: at the grasp's height
    ///   (±1.5 cm) and within 2 cm of it horizontally, *close* at the clean grasp; 5–15 cm
    ///   above it and within 3 cm, *descend* to it (correcting a pre-grasp that is off);
    /// - otherwise: the *pre-grasp* 12 cm over the clean grasp, hand open (this is also the
    ///   regrasp after a miss or a drop).
    pub fn label(&self, obs: &Observation, _history: &[StepRecord]) -> Result<Keypose, String> {
        let target = self
            .target
            .as_deref()
            .ok_or("the prompt names no observed object")?;
        let container = self
            .container
            .as_deref()
            .ok_or("the prompt names no observed container")?;
        let t = obs
            .object(target)
            .ok_or_else(|| format!("{target} is not observed"))?;
        let c = obs
            .object(container)
            .ok_or_else(|| format!("{container} is not observed"))?;
        let interior = self
            .catalogue
            .container(&c.kind)
            .map(|k| k.interior())
            .ok_or_else(|| format!("{} is not in the catalogue", c.kind))?;
        let g = self.grasp_geometry(obs)?;
        let tcp = obs.tcp.translation.vector;
        let to_target = t.pose.translation.vector - tcp;
        // Held: lifted in the hand, or grasped with the fingers around it, before it has been
        // lifted (the hand within 4 cm of its centre, or, on a tall object whose top is far
        // above its centre, anywhere between its bottom and its top: a bottle grasped near
        // its top is the target in the hand, to be lifted, not something else to let go of).
        let between = (g.bottom..=g.top + 0.01).contains(&tcp.z);
        let in_hand = obs.held.as_deref() == Some(target)
            || (obs.grasped
                && to_target.xy().norm() < 0.04
                && (to_target.z.abs() < 0.04 || between));
        let at = |pose: IsometryMatrix3<f64>, gripper| Keypose { pose, gripper };
        if in_hand {
            let cp = c.pose.translation.vector;
            let mut over = obs.tcp;
            over.translation.vector = Vector3::new(cp.x, cp.y, self.options.carry_height);
            let lower_z = cp.z + interior.rim() + (tcp.z - g.bottom) + 0.02;
            let off_centre = (tcp.xy() - cp.xy()).norm();
            return Ok(if off_centre <= 0.02 {
                if tcp.z <= lower_z + 0.02 {
                    at(obs.tcp, Gripper::Open)
                } else {
                    let mut p = over;
                    p.translation.vector.z = lower_z;
                    at(p, Gripper::Close)
                }
            } else if tcp.z >= self.options.carry_height - 0.03 {
                at(over, Gripper::Close)
            } else {
                let mut p = obs.tcp;
                p.translation.vector.z = self.options.carry_height;
                at(p, Gripper::Close)
            });
        }
        if obs.grasped {
            return Ok(at(obs.tcp, Gripper::Open));
        }
        let local = c
            .pose
            .inverse_transform_point(&nalgebra::Point3::from(t.pose.translation.vector));
        let hand_open = obs.gripper_width > 0.06;
        // Let go over the container: the hand up to 15 cm over the rim, or, over a tall
        // target, up to 5 cm more than the target is high (it was released from its top).
        let over_rim = 0.15f64.max(g.top - g.bottom + 0.05);
        if hand_open
            && interior.contains(&local, 0.05)
            && tcp.z < c.pose.translation.vector.z + interior.rim() + over_rim
        {
            return Ok(at(Self::above(&obs.tcp, 0.1), Gripper::Open));
        }
        let current_y = obs.tcp.rotation.matrix().column(1).into_owned();
        let (grasp, _) = g.pose(g.dir, &current_y);
        let lateral = (tcp.xy() - grasp.translation.vector.xy()).norm();
        let turned = obs.tcp.rotation.angle_to(&grasp.rotation);
        if hand_open && turned <= 10f64.to_radians() {
            let dz = tcp.z - grasp.translation.vector.z;
            if dz.abs() <= 0.015 && lateral <= 0.02 {
                return Ok(at(grasp, Gripper::Close));
            }
            if (0.05..=0.15).contains(&dz) && lateral <= 0.03 {
                return Ok(at(grasp, Gripper::Open));
            }
        }
        Ok(at(
            Self::above(&grasp, self.options.pregrasp_height),
            Gripper::Open,
        ))
    }
}

/// A policy whose every decision is labelled by the expert ([`Expert::label`]): the actor
/// (a learner, or a noisy expert for DART) acts, or, with probability `beta` per decision,
/// the expert's label is executed instead (DAgger's β-mixture). The step records keep the
/// label and who acted; a dataset trains on the labels.
pub struct Labelled {
    actor: Box<dyn Policy + Send>,
    actor_kind: crate::episode::Actor,
    labeller: Expert,
    beta: f64,
    rng: ChaCha8Rng,
    last: Option<crate::episode::Label>,
}

impl Labelled {
    /// `actor` labelled by `labeller` (a clean expert: its noise and injected misses are not
    /// used by [`Expert::label`]); `beta` in [0, 1] is the chance that the label is executed.
    pub fn new(
        actor: Box<dyn Policy + Send>,
        actor_kind: crate::episode::Actor,
        labeller: Expert,
        beta: f64,
        seed: u64,
    ) -> Self {
        Self {
            actor,
            actor_kind,
            labeller,
            beta: beta.clamp(0.0, 1.0),
            rng: ChaCha8Rng::seed_from_u64(seed ^ 0x5EED_DA66),
            last: None,
        }
    }
}

/// Injected failures for any policy (`astra eval --miss-first K` with a learned policy): the
/// first `K` grasps are moved sideways, along the pads' width, until the pads clear the
/// target by 1.2 cm (as [`ExpertOptions::miss_first`] does for the expert), so they close on
/// nothing and the policy must notice and regrasp. A grasp is the policy's descent (an open
/// keypose below the target's top + 5 cm) and the close that follows; both are moved by the
/// same offset, and the policy is told what was executed ([`Policy::executed_instead`]).
pub struct ForcedMiss {
    inner: Box<dyn Policy + Send>,
    geometry: Expert,
    left: usize,
    offset: Option<Vector3<f64>>,
}

impl ForcedMiss {
    /// `inner` with its first `misses` grasps forced beside the target (the catalogue gives
    /// the target's extent).
    pub fn new(inner: Box<dyn Policy + Send>, catalogue: Catalogue, misses: usize) -> Self {
        Self {
            inner,
            geometry: Expert::new(catalogue, ExpertOptions::default()),
            left: misses,
            offset: None,
        }
    }
}

impl Policy for ForcedMiss {
    fn reset(&mut self, prompt: &str, observation: &Observation) {
        self.inner.reset(prompt, observation);
        self.geometry.reset(prompt, observation);
        self.offset = None;
    }

    fn act(&mut self, history: &[StepRecord], obs: &Observation) -> Result<Keypose, String> {
        let mut k = self.inner.act(history, obs)?;
        if self.left == 0 {
            return Ok(k);
        }
        let g = self.geometry.grasp_geometry(obs)?;
        let descent = k.gripper == Gripper::Open && k.pose.translation.vector.z < g.top + 0.05;
        let close = k.gripper == Gripper::Close && !obs.grasped && obs.gripper_width > 0.02;
        if !(descent || close) {
            return Ok(k);
        }
        let offset = *self.offset.get_or_insert_with(|| {
            let x_axis = k.pose.rotation.matrix().column(0).into_owned();
            g.miss_offset(
                &Vector3::new(x_axis.x, x_axis.y, 0.0)
                    .try_normalize(1e-9)
                    .unwrap_or_else(Vector3::x),
            )
        });
        k.pose.translation.vector += offset;
        self.inner.executed_instead(&k)?;
        if close {
            self.left -= 1;
            self.offset = None;
        }
        Ok(k)
    }

    fn take_label(&mut self) -> Option<crate::episode::Label> {
        self.inner.take_label()
    }

    fn executed_instead(&mut self, keypose: &Keypose) -> Result<(), String> {
        self.inner.executed_instead(keypose)
    }
}

impl Policy for Labelled {
    fn reset(&mut self, prompt: &str, observation: &Observation) {
        self.actor.reset(prompt, observation);
        self.labeller.reset(prompt, observation);
        self.last = None;
    }

    fn act(&mut self, history: &[StepRecord], obs: &Observation) -> Result<Keypose, String> {
        use rand::Rng;
        let label = self.labeller.label(obs, history)?;
        // The actor decides every step (its history stays whole); the mixture may override.
        let own = self.actor.act(history, obs)?;
        let expert_acts = self.beta > 0.0 && self.rng.random::<f64>() < self.beta;
        let (action, actor) = if expert_acts {
            self.actor.executed_instead(&label)?;
            (label.clone(), crate::episode::Actor::Expert)
        } else {
            (own, self.actor_kind)
        };
        self.last = Some(crate::episode::Label {
            keypose: label,
            actor,
        });
        Ok(action)
    }

    fn take_label(&mut self) -> Option<crate::episode::Label> {
        self.last.take()
    }

    /// What was executed instead of the returned keypose (a goal the executor raised) goes to
    /// the actor, whose history it is.
    fn executed_instead(&mut self, keypose: &Keypose) -> Result<(), String> {
        self.actor.executed_instead(keypose)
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

    fn act(&mut self, history: &[StepRecord], obs: &Observation) -> Result<Keypose, String> {
        let target = self
            .target
            .clone()
            .ok_or("the prompt names no observed object")?;
        let container = self
            .container
            .clone()
            .ok_or("the prompt names no observed container")?;
        let held = obs.held.as_deref() == Some(target.as_str());
        // The last approach was cut short because what it went for moved: grasp it again
        // where it is now.
        let moved = history
            .last()
            .is_some_and(|s| matches!(s.outcome, crate::episode::Outcome::Interrupted(_)));
        let approaching = matches!(self.stage, Some(Stage::PreGrasp | Stage::Grasp));
        let next = match self.stage {
            _ if moved && approaching && !held => Stage::PreGrasp,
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
