//! Demonstration datasets: what `astra generate` writes and the policy trains on. The format
//! is [`astra_dataset`]'s types (the header, the episodes, the shards' summaries); this module
//! fills them from episode records: the object tokens ([`OBJECT_FEATURES`]: the vocabulary
//! ids of the object's kind, colour and size words (`regular` has id 0, the padding id),
//! whether it is a container, its position (m) and orientation quaternion (x, y, z, w), the
//! yaw and height of its clean top-down grasp for the hand as it is and its bottom's height
//! (`grasp_yaw`, rad, `grasp_z`, `bottom_z`, m; a container's rim and floor heights;
//! [`crate::expert::grasp_features`]); older datasets have the first 11 or 12), the
//! proprioception ([`PROPRIO_FEATURES`]: the 8 joint positions, the gripper width, whether the
//! gripper reports a grasp, and the TCP position and quaternion) and the actions as the
//! keypose's bins in [`crate::ACTION_NAMES`] order. Every object in the scene has a token
//! (target, distractors and container, in scene order; the number varies between episodes).
//!
//! Files contain no wall-clock times, so the same suite, seed and options give byte-identical
//! datasets; each file is written whole or not at all.

pub use astra_dataset::{ActionBins, Episode, Header, Step, Summary};

use crate::action::ActionSpace;
use crate::catalogue::{Catalogue, Size};
use crate::episode::{EpisodeRecord, Observation};
use crate::language::Tokenizer;

/// Names of the object-token features.
///
/// Checkpoints trained on an older layout, the first 11 (before `grasp_yaw`) or 12 (before
/// `grasp_z` and `bottom_z`), still run: the runner gives a model the first
/// `object_features` of them ([`OLDER_OBJECT_FEATURES`]).
pub const OBJECT_FEATURES: [&str; 14] = [
    "kind_id",
    "color_id",
    "size_id",
    "is_container",
    "x",
    "y",
    "z",
    "qx",
    "qy",
    "qz",
    "qw",
    "grasp_yaw",
    "grasp_z",
    "bottom_z",
];

/// The object features of datasets and checkpoints made before `grasp_yaw`: the first 11.
pub const LEGACY_OBJECT_FEATURES: usize = 11;

/// The older layouts a checkpoint may have been trained on (the first N of
/// [`OBJECT_FEATURES`]): before `grasp_yaw` ([`LEGACY_OBJECT_FEATURES`]), and before
/// `grasp_z` and `bottom_z`.
pub const OLDER_OBJECT_FEATURES: [usize; 2] = [LEGACY_OBJECT_FEATURES, 12];

/// Names of the proprioception features.
pub const PROPRIO_FEATURES: [&str; 17] = [
    "q1",
    "q2",
    "q3",
    "q4",
    "q5",
    "q6",
    "q7",
    "finger",
    "gripper_width",
    "grasped",
    "tcp_x",
    "tcp_y",
    "tcp_z",
    "tcp_qx",
    "tcp_qy",
    "tcp_qz",
    "tcp_qw",
];

fn quat(x: &nalgebra::IsometryMatrix3<f64>) -> [f64; 4] {
    let q = nalgebra::UnitQuaternion::from_rotation_matrix(&x.rotation);
    [q.i, q.j, q.k, q.w]
}

/// The object tokens of an observation ([`OBJECT_FEATURES`]; `catalogue` gives the shapes
/// behind `grasp_yaw`, `grasp_z` and `bottom_z`, [`crate::expert::grasp_features`]).
pub fn object_tokens(obs: &Observation, vocab: &Tokenizer, catalogue: &Catalogue) -> Vec<Vec<f64>> {
    obs.objects
        .iter()
        .map(|o| {
            let id = |w: &str| f64::from(vocab.id(w).unwrap_or(crate::language::UNK));
            let size = match o.size {
                Size::Regular => 0.0,
                s => id(s.word().unwrap_or("")),
            };
            let kind = crate::language::words(&o.kind.replace('_', " "));
            let t = o.pose.translation.vector;
            let q = quat(&o.pose);
            let [grasp_yaw, grasp_z, bottom_z] =
                crate::expert::grasp_features(catalogue, o, &obs.tcp);
            vec![
                id(kind.first().map_or("", String::as_str)),
                id(&o.color),
                size,
                f64::from(u8::from(o.is_container)),
                t.x,
                t.y,
                t.z,
                q[0],
                q[1],
                q[2],
                q[3],
                grasp_yaw,
                grasp_z,
                bottom_z,
            ]
        })
        .collect()
}

/// The proprioception token of an observation.
pub fn proprio(obs: &Observation) -> Vec<f64> {
    let mut v: Vec<f64> = obs.q.clone();
    v.resize(8, 0.0);
    let t = obs.tcp.translation.vector;
    v.extend([
        obs.gripper_width,
        f64::from(u8::from(obs.grasped)),
        t.x,
        t.y,
        t.z,
    ]);
    v.extend(quat(&obs.tcp));
    v
}

/// One episode as the dataset stores it: `index` in the dataset, the steps' actions (and,
/// where the record has them, labels and actors) as the bins of `space` (empty for a keypose
/// outside it).
pub fn episode(
    index: usize,
    r: &EpisodeRecord,
    vocab: &Tokenizer,
    catalogue: &Catalogue,
    space: &ActionSpace,
) -> Episode {
    let bins = |k| space.discretise(k).map(|b| b.to_vec()).unwrap_or_default();
    Episode {
        index,
        task: r.task.clone(),
        split: r.split.clone(),
        seed: r.seed,
        prompt: r.prompt.clone(),
        prompt_tokens: vocab.encode(&r.prompt),
        success: r.success,
        grasp_attempts: r.grasp_attempts,
        regrasps: r.regrasps,
        steps: r
            .steps
            .iter()
            .map(|s| Step {
                objects: object_tokens(&s.observation, vocab, catalogue),
                proprio: proprio(&s.observation),
                action: bins(&s.action),
                outcome: s.outcome.kind().to_string(),
                label: s.label.as_ref().map(bins),
                actor: s.actor.map(|a| a.name().to_string()),
            })
            .collect(),
    }
}

/// The dataset's action space as its header states it.
pub fn action_bins(space: &ActionSpace) -> ActionBins {
    ActionBins {
        lo: space.lo,
        hi: space.hi,
        position_bins: space.position_bins,
        rotation_bins: space.rotation_bins,
        bins: space.bins().to_vec(),
    }
}
