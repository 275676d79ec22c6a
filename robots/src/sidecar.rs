//! The sidecar file: what a URDF has no field for.
//!
//! ```toml
//! base = "panda_link0"          # optional: the frame the robot stands on (default: the root)
//! tcp = "panda_hand_tcp"        # optional: the tool centre point
//!
//! [joints.panda_joint1]         # optional, per joint
//! acceleration = 15.0           # rad/s² (m/s² for prismatic joints)
//! jerk = 7500.0                 # rad/s³
//!
//! [configurations]              # named configurations: values for the independent joints in
//! ready = [0.0, -0.785, 0.0]    # configuration order; trailing joints take 0 clamped
//!
//! [collision]
//! safety_margin = 0.01          # m by which the rounded collision shapes (capsules, spheres) exceed the true geometry
//! allowed_pairs = [["panda_link0", "panda_link1"]]   # link pairs never checked
//!
//! [gripper]                     # optional: the hand and the links that touch what it holds
//! hand = "panda_hand"           # the link a grasped object is attached to
//! fingers = ["panda_leftfinger", "panda_rightfinger"]   # each a link below the hand
//! ```
//!
//! Unknown keys, unknown links or joints, non-positive limits, configurations of the wrong
//! length or outside the joint limits are errors that name the key.

use std::collections::BTreeMap;

use serde::Deserialize;

use crate::error::RobotError;
use crate::model::RobotModel;

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct SidecarFile {
    base: Option<String>,
    tcp: Option<String>,
    #[serde(default)]
    joints: BTreeMap<String, JointExtra>,
    #[serde(default)]
    configurations: BTreeMap<String, Vec<f64>>,
    collision: Option<CollisionSection>,
    gripper: Option<GripperSection>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct GripperSection {
    hand: String,
    fingers: Vec<String>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct JointExtra {
    acceleration: Option<f64>,
    jerk: Option<f64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct CollisionSection {
    safety_margin: Option<f64>,
    #[serde(default)]
    allowed_pairs: Vec<[String; 2]>,
}

pub(crate) fn apply_sidecar(
    model: &mut RobotModel,
    source_name: &str,
    text: &str,
) -> Result<(), RobotError> {
    let err = |message: String| RobotError::Sidecar {
        source_name: source_name.to_string(),
        message,
    };
    let file: SidecarFile = toml::from_str(text).map_err(|e| {
        // One line: "line L, column C: message" (toml's own Display spans several lines).
        let at = e.span().map(|span| {
            let (line, column) = crate::error::line_column(text, span.start);
            format!("line {line}, column {column}: ")
        });
        err(format!(
            "{}{}",
            at.unwrap_or_default(),
            e.message().trim().replace('\n', " ")
        ))
    })?;
    let link = |key: &str, name: &str| {
        model
            .link_id(name)
            .map_err(|_| err(format!("`{key}`: unknown link `{name}`")))
    };
    let base = file.base.as_deref().map(|b| link("base", b)).transpose()?;
    let tcp = file.tcp.as_deref().map(|t| link("tcp", t)).transpose()?;

    let mut extras = Vec::new();
    for (name, extra) in &file.joints {
        let id = model
            .joint_id(name)
            .map_err(|_| err(format!("`joints.{name}`: unknown joint")))?;
        if !model.joint(id).kind.is_movable() {
            return Err(err(format!(
                "`joints.{name}`: the joint is fixed and has no limits"
            )));
        }
        for (field, value) in [("acceleration", extra.acceleration), ("jerk", extra.jerk)] {
            if let Some(v) = value
                && !(v.is_finite() && v > 0.0)
            {
                return Err(err(format!(
                    "`joints.{name}.{field}` = {v}: must be a positive finite number"
                )));
            }
        }
        extras.push((id, extra.acceleration, extra.jerk));
    }

    let mut configurations = Vec::new();
    for (name, values) in &file.configurations {
        let key = format!("configurations.{name}");
        if let Some(i) = values.iter().position(|v| !v.is_finite()) {
            return Err(err(format!("`{key}`: value {} is not finite", i + 1)));
        }
        let q = model
            .complete_configuration(values)
            .map_err(|m| err(format!("`{key}`: {m}")))?;
        if let Some((i, v)) = model.limit_violations(&q).first() {
            let l = model.dof_limits(*i);
            return Err(err(format!(
                "`{key}`: joint `{}` = {v} is outside its limits [{}, {}]",
                model.dof_names()[*i],
                l.lower,
                l.upper
            )));
        }
        configurations.push((name.clone(), q));
    }

    let mut pairs = Vec::new();
    let mut margin = 0.0;
    if let Some(c) = &file.collision {
        if let Some(m) = c.safety_margin {
            if !(m.is_finite() && m >= 0.0) {
                return Err(err(format!(
                    "`collision.safety_margin` = {m}: must be a non-negative finite number"
                )));
            }
            margin = m;
        }
        for [a, b] in &c.allowed_pairs {
            let a = link("collision.allowed_pairs", a)?;
            let b = link("collision.allowed_pairs", b)?;
            pairs.push(if a <= b { (a, b) } else { (b, a) });
        }
    }
    pairs.sort();
    pairs.dedup();

    let gripper = match &file.gripper {
        None => None,
        Some(g) => {
            let hand = link("gripper.hand", &g.hand)?;
            if g.fingers.is_empty() {
                return Err(err(
                    "`gripper.fingers`: give at least one finger link".into()
                ));
            }
            let mut fingers = Vec::new();
            for f in &g.fingers {
                let id = link("gripper.fingers", f)?;
                let below = model.chain(&g.hand, f).is_ok_and(|c| !c.joints.is_empty());
                if !below {
                    return Err(err(format!(
                        "`gripper.fingers`: `{f}` is not a link below the hand `{}`",
                        g.hand
                    )));
                }
                if fingers.contains(&id) {
                    return Err(err(format!("`gripper.fingers`: `{f}` is listed twice")));
                }
                fingers.push(id);
            }
            Some((hand, fingers))
        }
    };

    for (id, acceleration, jerk) in extras {
        if let Some(l) = model.joints[id.0].limits.as_mut() {
            l.acceleration = acceleration.or(l.acceleration);
            l.jerk = jerk.or(l.jerk);
        }
    }
    model.base = base;
    model.tcp = tcp;
    model.configurations = configurations;
    model.allowed_pairs = pairs;
    model.safety_margin = margin;
    model.gripper = gripper;
    Ok(())
}
