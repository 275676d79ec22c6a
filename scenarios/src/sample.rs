//! Episodes drawn from a task: where the target, the container and the distractors stand,
//! how the robot starts, and which prompt paraphrase is used, all from one seed.
//!
//! Placement: the container stands in [`Placement::container`], the target and distractors in
//! [`Placement::objects`] (regions of the table top, base frame), each at a uniformly random
//! yaw, resting on the table (their lowest point at `z = 0`), their footprints (bounding
//! rectangles in the table plane, turned with them) at least [`Placement::clearance`] apart.
//! Distractors are catalogue objects at the regular size that are neither the target's
//! kind-and-colour nor the container. A split with a scale jitter ([`Split::scale`]) scales
//! the target and each distractor by its own factor. The robot
//! starts at `ready` with every arm joint offset uniformly by up to
//! [`Placement::start_noise_rad`] (within its limits) and the hand open.

use astra_control::scene::{Scene, SceneBody};
use nalgebra::IsometryMatrix3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::catalogue::Size;
use crate::language;
use crate::suite::{DistractorWords, Split, Suite, Task};

/// Where things may be placed.
#[derive(Debug, Clone, PartialEq)]
pub struct Placement {
    /// `[x_lo, y_lo, x_hi, y_hi]` for the target and distractors (m).
    pub objects: [f64; 4],
    /// `[x_lo, y_lo, x_hi, y_hi]` for the container's centre (m).
    pub container: [f64; 4],
    /// Gap between footprints (m).
    pub clearance: f64,
    /// Gap between the container and anything else (m): room for the hand (it reaches
    /// 10 cm to either side of its fingers) to grasp next to the container's walls.
    pub container_clearance: f64,
    /// Every footprint's centre within this range of distances from the robot's base (m).
    pub reach: [f64; 2],
    /// Largest offset of each arm joint from `ready` at the start (rad).
    pub start_noise_rad: f64,
}

impl Default for Placement {
    fn default() -> Self {
        Self {
            objects: [0.25, -0.5, 0.72, 0.5],
            container: [0.4, -0.3, 0.6, 0.3],
            clearance: 0.02,
            container_clearance: 0.07,
            reach: [0.3, 0.75],
            start_noise_rad: 0.1,
        }
    }
}

/// What a body in a drawn scene is (the catalogue entry it came from).
#[derive(Debug, Clone, PartialEq)]
pub struct BodyLabel {
    /// Its body name in the scene.
    pub name: String,
    /// Catalogue kind (`apple`, `bin`, ...).
    pub kind: String,
    /// Colour name.
    pub color: String,
    /// Size word (containers: regular).
    pub size: Size,
    /// Its lengths relative to the catalogue's shape (the size's scale times the split's
    /// jitter, [`Split::scale`]).
    pub scale: f64,
    /// Its height's further factor (the split's height jitter, [`Split::stretch`]; 1 for
    /// shapes that do not stretch and splits without one).
    pub stretch: f64,
    /// Whether it is the container.
    pub is_container: bool,
}

impl BodyLabel {
    /// `small red apple`, `blue bin`: its size word (if not regular), colour and kind.
    pub fn words(&self) -> String {
        crate::episode::object_words(self.size, &self.color, &self.kind)
    }
}

/// One drawn episode.
#[derive(Debug, Clone)]
pub struct EpisodeSetup {
    /// The task.
    pub task: Task,
    /// The split it was drawn for.
    pub split: String,
    /// The seed it was drawn from.
    pub seed: u64,
    /// The prompt.
    pub prompt: String,
    /// The scene: table and container (obstacles), target and distractors (objects).
    pub scene: Scene,
    /// The target's body name in the scene.
    pub target: String,
    /// The container's body name in the scene.
    pub container: String,
    /// The robot's start configuration.
    pub start: Vec<f64>,
    /// What each object and the container are: the objects in scene order (the target, then
    /// the distractors), then the container.
    pub labels: Vec<BodyLabel>,
    /// The split's disturbance as drawn for this episode.
    pub disturbance: Option<DrawnDisturbance>,
}

/// A split's [`crate::suite::Disturbance`] as drawn for one episode.
#[derive(Debug, Clone, PartialEq)]
pub enum DrawnDisturbance {
    /// Move the target `distance` (m) along the horizontal direction at `direction` (rad,
    /// from the base's x axis) at `at_s` (s), or before the hand first closes if that is
    /// sooner.
    Target {
        /// When (s).
        at_s: f64,
        /// How far (m).
        distance: f64,
        /// Which way (rad).
        direction: f64,
    },
    /// Knock the held target out of the hand (fingers open, a push of `speed` m/s along
    /// `direction`) once it has been held `after_s` lifted.
    Grasp {
        /// How long it is held lifted first (s).
        after_s: f64,
        /// The push (m/s).
        speed: f64,
        /// Which way (rad).
        direction: f64,
    },
    /// Push the hand with `force` (N) along `direction` for
    /// [`crate::suite::ARM_PUSH_S`], at the first moment after `at_s` that the arm moves.
    Arm {
        /// Not before (s).
        at_s: f64,
        /// How hard (N).
        force: f64,
        /// Which way (rad).
        direction: f64,
    },
}

/// Why an episode could not be drawn.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SampleError {
    /// No free spot was found.
    #[error("task {task}: no free spot for {what} after {tries} tries")]
    Crowded {
        /// The task.
        task: String,
        /// What could not be placed.
        what: String,
        /// Attempts made.
        tries: usize,
    },
    /// The catalogue entry does not build (a bug in a validated suite).
    #[error("task {task}: {message}")]
    Build {
        /// The task.
        task: String,
        /// What went wrong.
        message: String,
    },
}

/// The table (top at z = 0) and the floor 76 cm below it, which catches what falls off.
const TABLE: &str = "[[obstacle]]\nname = \"table\"\nshape = \"box\"\nsize = [1.4, 1.8, 0.04]\nposition = [0.35, 0.0, -0.02]\ncolor = \"wood\"\n[[obstacle]]\nname = \"floor\"\nshape = \"box\"\nsize = [200.0, 200.0, 0.1]\nposition = [0.0, 0.0, -0.81]\ncolor = \"gray\"\n";
const TRIES: usize = 500;

/// A footprint on the table: a rectangle with centre, half extents and yaw, and the margin it
/// keeps to others.
#[derive(Debug, Clone, Copy)]
struct Footprint {
    c: [f64; 2],
    half: [f64; 2],
    yaw: f64,
    margin: f64,
}

impl Footprint {
    fn axes(&self) -> [[f64; 2]; 2] {
        let (s, c) = self.yaw.sin_cos();
        [[c, s], [-s, c]]
    }

    /// Whether two footprints are closer than the larger of their margins (separating axis
    /// test on the rectangles grown by half of it each).
    fn overlaps(&self, o: &Footprint) -> bool {
        let gap = self.margin.max(o.margin);
        let d = [o.c[0] - self.c[0], o.c[1] - self.c[1]];
        let (a, b) = (self.axes(), o.axes());
        let radius = |f: &Footprint, axes: &[[f64; 2]; 2], n: [f64; 2]| {
            (0..2)
                .map(|i| (f.half[i] + gap / 2.0) * (axes[i][0] * n[0] + axes[i][1] * n[1]).abs())
                .sum::<f64>()
        };
        a.iter().chain(b.iter()).all(|n| {
            let dist = (d[0] * n[0] + d[1] * n[1]).abs();
            dist <= radius(self, &a, *n) + radius(o, &b, *n)
        })
    }
}

/// The body's lowest point and its footprint's half extents (its bounding box in the table
/// plane, before the yaw) when placed at the origin unturned.
fn extent(body: &SceneBody) -> (f64, [f64; 2]) {
    let aabb = body
        .shape
        .compute_aabb(&astra_robots::geometry::to_parry_pose(&body.pose));
    let hx = aabb.mins.x.abs().max(aabb.maxs.x.abs()) as f64;
    let hy = aabb.mins.y.abs().max(aabb.maxs.y.abs()) as f64;
    (aabb.mins.z as f64, [hx, hy])
}

/// Draws an episode of `task` for `split` from `seed`.
///
/// ```
/// use astra_scenarios::{Suite, sample::{draw, Placement}};
/// let suite = Suite::builtin_train();
/// let split = suite.split("train").unwrap();
/// let task = suite.task("red_apple_into_blue_bin").unwrap();
/// let a = draw(&suite, split, task, 7, &Placement::default())?;
/// let b = draw(&suite, split, task, 7, &Placement::default())?;
/// assert_eq!(a.start, b.start);
/// assert!((2..=4).contains(&(a.scene.objects.len() - 1)));
/// # Ok::<(), astra_scenarios::sample::SampleError>(())
/// ```
pub fn draw(
    suite: &Suite,
    split: &Split,
    task: &Task,
    seed: u64,
    placement: &Placement,
) -> Result<EpisodeSetup, SampleError> {
    // A crowded layout is drawn again from the next stream of the same seed.
    let mut last = None;
    for attempt in 0..LAYOUTS {
        match draw_once(suite, split, task, seed, attempt, placement) {
            Err(e @ SampleError::Crowded { .. }) => last = Some(e),
            other => return other,
        }
    }
    Err(last.unwrap_or(SampleError::Crowded {
        task: task.name.clone(),
        what: "the layout".into(),
        tries: 0,
    }))
}

const LAYOUTS: u64 = 20;

fn draw_once(
    suite: &Suite,
    split: &Split,
    task: &Task,
    seed: u64,
    attempt: u64,
    placement: &Placement,
) -> Result<EpisodeSetup, SampleError> {
    let build = |message: String| SampleError::Build {
        task: task.name.clone(),
        message,
    };
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(attempt);
    let mut scene =
        Scene::from_toml_str(TABLE, "<table>", None).map_err(|e| build(e.to_string()))?;
    let cat = &suite.catalogue;
    let container_type = cat
        .container(&task.container.object)
        .ok_or_else(|| build(format!("unknown container {}", task.container.object)))?;
    let target_type = cat
        .object(&task.target.object)
        .ok_or_else(|| build(format!("unknown object {}", task.target.object)))?;
    // The footprints of everything placed so far.
    let mut placed: Vec<Footprint> = Vec::new();
    let mut place = |rng: &mut ChaCha8Rng,
                     what: &str,
                     region: [f64; 4],
                     margin: f64,
                     make: &dyn Fn([f64; 3], f64) -> Result<SceneBody, String>|
     -> Result<SceneBody, SampleError> {
        // The footprint before the yaw, once: building a body goes through the scene parser.
        let (z_lo, half) = extent(&make([0.0; 3], 0.0).map_err(&build)?);
        for _ in 0..TRIES {
            let yaw = rng.random_range(-std::f64::consts::PI..std::f64::consts::PI);
            let x = rng.random_range(region[0]..region[2]);
            let y = rng.random_range(region[1]..region[3]);
            let d = x.hypot(y);
            let fp = Footprint {
                c: [x, y],
                half,
                yaw,
                margin,
            };
            if d >= placement.reach[0]
                && d <= placement.reach[1]
                && placed.iter().all(|p| !p.overlaps(&fp))
            {
                placed.push(fp);
                let mut body = make([0.0; 3], yaw).map_err(&build)?;
                body.pose = IsometryMatrix3::from_parts(
                    nalgebra::Translation3::new(x, y, -z_lo),
                    body.pose.rotation,
                );
                return Ok(body);
            }
        }
        Err(SampleError::Crowded {
            task: task.name.clone(),
            what: what.to_string(),
            tries: TRIES,
        })
    };
    let container_name = format!("{}_{}", task.container.color, task.container.object);
    let container = place(
        &mut rng,
        &container_name,
        placement.container,
        placement.container_clearance,
        &|p, yaw| container_type.body(&container_name, &task.container.color, p, yaw),
    )?;
    scene.obstacles.push(container);
    let mut target_name = format!("{}_{}", task.target.color, task.target.object);
    if let Some(w) = task.target.size.word() {
        target_name = format!("{w}_{target_name}");
    }
    // The split's scale jitter (drawn only when it has one, so that splits without keep
    // their episodes). A target is drawn no wider than the hand opens.
    let jitter = |rng: &mut ChaCha8Rng, max: f64| match split.scale {
        Some([lo, hi]) => {
            let hi = hi.min(max);
            rng.random_range(lo.min(hi)..=hi)
        }
        None => 1.0,
    };
    let fits = target_type
        .grasp_width_scaled(task.target.size.scale())
        .map_or(f64::INFINITY, |w| crate::catalogue::MAX_GRASP_WIDTH / w);
    let target_scale = task.target.size.scale() * jitter(&mut rng, fits);
    // The height jitter: drawn only for splits with one and kinds that stretch, after the
    // scale, so that everything else keeps its episodes.
    let stretch = |rng: &mut ChaCha8Rng, o: &crate::catalogue::ObjectType| match split.stretch {
        Some([lo, hi]) if o.stretches() => {
            let hi = hi.min(o.max_stretch());
            rng.random_range(lo.min(hi)..=hi)
        }
        _ => 1.0,
    };
    let target_stretch = stretch(&mut rng, target_type);
    let target = place(
        &mut rng,
        &target_name,
        placement.objects,
        placement.clearance,
        &|p, yaw| {
            target_type.body_shaped(
                &target_name,
                &task.target.color,
                target_scale,
                target_stretch,
                p,
                yaw,
            )
        },
    )?;
    scene.objects.push(target);
    let label = |name: &str, kind: &str, color: &str, size: Size, scale: [f64; 2]| BodyLabel {
        name: name.to_string(),
        kind: kind.to_string(),
        color: color.to_string(),
        size,
        scale: scale[0],
        stretch: scale[1],
        is_container: false,
    };
    let mut labels = vec![label(
        &target_name,
        &task.target.object,
        &task.target.color,
        task.target.size,
        [target_scale, target_stretch],
    )];
    let [lo, hi] = split.distractors;
    let n = rng.random_range(lo..=hi);
    let candidates = match split.distractor_words {
        DistractorWords::Catalogue => Vec::new(),
        DistractorWords::Tasks => suite.distractor_candidates(split, task),
    };
    for k in 0..n {
        let (o, color) = match split.distractor_words {
            // Any object but the target's kind in the target's colour (drawn as before the
            // other choice existed, so that those splits keep their episodes).
            DistractorWords::Catalogue => loop {
                let o = &cat.objects[rng.random_range(0..cat.objects.len())];
                let color = &o.colors[rng.random_range(0..o.colors.len())];
                if !(o.name == task.target.object && *color == task.target.color) {
                    break (o, color.clone());
                }
            },
            DistractorWords::Tasks => {
                let (i, color) = candidates
                    .get(rng.random_range(0..candidates.len().max(1)))
                    .ok_or_else(|| build("no object may be a distractor".into()))?;
                (&cat.objects[*i], color.clone())
            }
        };
        let name = format!("distractor{k}_{color}_{}", o.name);
        let scale = jitter(&mut rng, f64::INFINITY);
        let height = stretch(&mut rng, o);
        let body = place(
            &mut rng,
            &name,
            placement.objects,
            placement.clearance,
            &|p, yaw| o.body_shaped(&name, &color, scale, height, p, yaw),
        )?;
        scene.objects.push(body);
        labels.push(label(
            &name,
            &o.name,
            &color,
            Size::Regular,
            [scale, height],
        ));
    }
    // The start: `ready` with noise, hand open.
    let panda = astra_robots::panda();
    let mut start = panda
        .configuration("ready_open")
        .ok_or_else(|| build("the Panda has no `ready_open`".into()))?
        .to_vec();
    let (qlo, qhi) = panda.position_limits();
    for (d, q) in start.iter_mut().enumerate().take(7) {
        let noise = rng.random_range(-placement.start_noise_rad..=placement.start_noise_rad);
        *q = (*q + noise).clamp(qlo[d], qhi[d]);
    }
    let template = rng.random_range(0..language::TEMPLATES.len());
    // Drawn last, and only for splits with one, so that other splits keep their episodes.
    let disturbance = split.disturbance.as_ref().map(|d| match d {
        crate::suite::Disturbance::Target { distance: [lo, hi] } => {
            let [t0, t1] = crate::suite::TARGET_DISTURBANCE_WINDOW_S;
            DrawnDisturbance::Target {
                at_s: rng.random_range(t0..=t1),
                distance: rng.random_range(*lo..=*hi),
                direction: rng.random_range(-std::f64::consts::PI..std::f64::consts::PI),
            }
        }
        crate::suite::Disturbance::Arm { force: [lo, hi] } => {
            let [t0, t1] = crate::suite::ARM_DISTURBANCE_WINDOW_S;
            DrawnDisturbance::Arm {
                at_s: rng.random_range(t0..=t1),
                force: rng.random_range(*lo..=*hi),
                direction: rng.random_range(-std::f64::consts::PI..std::f64::consts::PI),
            }
        }
        crate::suite::Disturbance::Grasp { speed: [lo, hi] } => {
            let [t0, t1] = crate::suite::GRASP_DISTURBANCE_DELAY_S;
            DrawnDisturbance::Grasp {
                after_s: rng.random_range(t0..=t1),
                speed: rng.random_range(*lo..=*hi),
                direction: rng.random_range(-std::f64::consts::PI..std::f64::consts::PI),
            }
        }
    });
    labels.push(BodyLabel {
        is_container: true,
        ..label(
            &container_name,
            &task.container.object,
            &task.container.color,
            Size::Regular,
            [1.0, 1.0],
        )
    });
    Ok(EpisodeSetup {
        task: task.clone(),
        split: split.name.clone(),
        seed,
        prompt: task.prompt(template),
        scene,
        target: target_name,
        labels,
        container: container_name,
        start,
        disturbance,
    })
}
