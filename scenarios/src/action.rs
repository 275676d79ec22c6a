//! The keypose action space: a TCP pose in the robot's base frame, discretised per dimension,
//! plus the gripper command.
//!
//! A keypose has [`ACTION_DIMS`] = 7 discrete dimensions, in this order: x, y, z (bins over the
//! workspace box), roll, pitch, yaw (bins over `[-π, π)` of the URDF convention
//! `R = Rz(yaw)·Ry(pitch)·Rx(roll)`), and the gripper (0 = close, 1 = open).
//!
//! Bin `i` of a dimension with range `[lo, hi)` and `n` bins stands for its centre
//! `lo + (i + ½)·(hi − lo)/n`; a value maps to the bin containing it, clamped to the range.
//! **Quantisation error**: inside the box, each position coordinate is off by at most half its
//! bin width (with the default 100/100/50 bins over 0.6 × 1.0 × 0.5 m: 3, 5 and 5 mm, at
//! most 7.7 mm in all); each angle by at most half a rotation bin (72 bins: 2.5°), and the
//! rotation as a whole by at most the sum of the three (7.5°), since
//! `angle(Rz Ry Rx, Rz' Ry' Rx') ≤ |Δyaw| + |Δpitch| + |Δroll|`. Both bounds are tested.

use nalgebra::{IsometryMatrix3, Rotation3, Translation3, Vector3};
use serde::{Deserialize, Serialize};

/// Number of action dimensions: x, y, z, roll, pitch, yaw, gripper.
pub const ACTION_DIMS: usize = 7;

/// Names of the action dimensions, in order.
pub const ACTION_NAMES: [&str; ACTION_DIMS] = ["x", "y", "z", "roll", "pitch", "yaw", "gripper"];

/// The gripper command of a keypose.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Gripper {
    /// Close (grasp): bin 0.
    Close,
    /// Open (release): bin 1.
    Open,
}

/// A continuous keypose: where the TCP should be and what the gripper should do there.
#[derive(Debug, Clone, PartialEq)]
pub struct Keypose {
    /// `X_BT`: the TCP pose in the robot's base frame.
    pub pose: IsometryMatrix3<f64>,
    /// The gripper command.
    pub gripper: Gripper,
}

impl Keypose {
    /// The keypose of the values x, y, z (m), roll, pitch, yaw (rad, `R = Rz(yaw)·Ry(pitch)·
    /// Rx(roll)`) and the gripper (below 0.5 closes, else opens), in [`ACTION_NAMES`] order.
    pub fn from_values(v: &[f64; ACTION_DIMS]) -> Self {
        Keypose {
            pose: IsometryMatrix3::from_parts(
                Translation3::from(Vector3::new(v[0], v[1], v[2])),
                Rotation3::from_euler_angles(v[3], v[4], v[5]),
            ),
            gripper: if v[6] < 0.5 {
                Gripper::Close
            } else {
                Gripper::Open
            },
        }
    }

    /// Its values in [`ACTION_NAMES`] order (the gripper 0 close, 1 open):
    /// [`Keypose::from_values`]'s inverse, the rotation as its roll, pitch and yaw.
    pub fn values(&self) -> [f64; ACTION_DIMS] {
        let t = self.pose.translation.vector;
        let (roll, pitch, yaw) = self.pose.rotation.euler_angles();
        let g = match self.gripper {
            Gripper::Close => 0.0,
            Gripper::Open => 1.0,
        };
        [t.x, t.y, t.z, roll, pitch, yaw, g]
    }
}

/// A discrete keypose: one bin index per dimension.
pub type Bins = [usize; ACTION_DIMS];

/// Why a keypose cannot be discretised.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ActionError {
    /// A coordinate or angle is NaN or infinite.
    #[error("keypose {dimension} is not finite")]
    NotFinite {
        /// The dimension's name.
        dimension: &'static str,
    },
    /// A bin index is out of range.
    #[error("bin {bin} of {dimension} is out of range (it has {bins} bins)")]
    BinOutOfRange {
        /// The dimension's name.
        dimension: &'static str,
        /// The index given.
        bin: usize,
        /// How many bins the dimension has.
        bins: usize,
    },
    /// The space's configuration is unusable.
    #[error("action space: {0}")]
    Invalid(String),
}

/// The discretisation: the workspace box and the bins per dimension.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActionSpace {
    /// Lower corner of the workspace box (m, base frame).
    pub lo: [f64; 3],
    /// Upper corner of the workspace box (m, base frame).
    pub hi: [f64; 3],
    /// Bins along x, y, z.
    pub position_bins: [usize; 3],
    /// Bins per rotation axis over `[-π, π)`.
    pub rotation_bins: usize,
}

impl Default for ActionSpace {
    /// The tabletop in front of the Panda: x 0.2..0.8 m, y −0.5..0.5 m, z 0..0.5 m above the
    /// table, 100/100/50 position bins and 72 rotation bins (5°) per axis.
    fn default() -> Self {
        Self {
            lo: [0.2, -0.5, 0.0],
            hi: [0.8, 0.5, 0.5],
            position_bins: [100, 100, 50],
            rotation_bins: 72,
        }
    }
}

impl ActionSpace {
    /// Checks the configuration: a box with positive extents and at least one bin everywhere.
    pub fn validate(&self) -> Result<(), ActionError> {
        for (d, name) in ACTION_NAMES.iter().enumerate().take(3) {
            if !(self.lo[d].is_finite() && self.hi[d].is_finite() && self.lo[d] < self.hi[d]) {
                return Err(ActionError::Invalid(format!(
                    "{name}: lo {} must be below hi {}",
                    self.lo[d], self.hi[d]
                )));
            }
            if self.position_bins[d] == 0 {
                return Err(ActionError::Invalid(format!(
                    "{name}: needs at least one bin"
                )));
            }
        }
        if self.rotation_bins == 0 {
            return Err(ActionError::Invalid(
                "rotation_bins must be at least 1".into(),
            ));
        }
        Ok(())
    }

    /// Bins per dimension, in [`ACTION_NAMES`] order (the gripper has 2).
    ///
    /// ```
    /// let space = astra_scenarios::ActionSpace::default();
    /// assert_eq!(space.bins(), [100, 100, 50, 72, 72, 72, 2]);
    /// ```
    pub fn bins(&self) -> [usize; ACTION_DIMS] {
        let [bx, by, bz] = self.position_bins;
        let r = self.rotation_bins;
        [bx, by, bz, r, r, r, 2]
    }

    fn range(&self, d: usize) -> (f64, f64) {
        if d < 3 {
            (self.lo[d], self.hi[d])
        } else {
            (-std::f64::consts::PI, std::f64::consts::PI)
        }
    }

    /// Half the bin width of each continuous dimension: the largest quantisation error
    /// inside the range (m for x, y, z; rad for the angles).
    pub fn half_widths(&self) -> [f64; 6] {
        let bins = self.bins();
        std::array::from_fn(|d| {
            let (lo, hi) = self.range(d);
            (hi - lo) / bins[d] as f64 / 2.0
        })
    }

    /// The bins of a keypose (positions clamped to the box; angles wrapped to `[-π, π)`).
    ///
    /// ```
    /// use astra_scenarios::{ActionSpace, Gripper, Keypose};
    /// use nalgebra::{IsometryMatrix3, Rotation3, Translation3, Vector3};
    /// let space = ActionSpace::default();
    /// let down = Rotation3::from_euler_angles(std::f64::consts::PI, 0.0, 0.3);
    /// let k = Keypose {
    ///     pose: IsometryMatrix3::from_parts(Translation3::new(0.5, 0.1, 0.2), down),
    ///     gripper: Gripper::Open,
    /// };
    /// let bins = space.discretise(&k)?;
    /// let back = space.continuous(&bins)?;
    /// assert!((back.pose.translation.vector - k.pose.translation.vector).norm() < 0.0078);
    /// assert!(back.pose.rotation.angle_to(&k.pose.rotation) < 7.5f64.to_radians());
    /// assert_eq!(back.gripper, Gripper::Open);
    /// # Ok::<(), astra_scenarios::ActionError>(())
    /// ```
    pub fn discretise(&self, keypose: &Keypose) -> Result<Bins, ActionError> {
        let t = keypose.pose.translation.vector;
        let (roll, pitch, yaw) = keypose.pose.rotation.euler_angles();
        let values = [t.x, t.y, t.z, roll, pitch, yaw];
        let bins = self.bins();
        let mut out = [0; ACTION_DIMS];
        for d in 0..6 {
            let v = values[d];
            if !v.is_finite() {
                return Err(ActionError::NotFinite {
                    dimension: ACTION_NAMES[d],
                });
            }
            let (lo, hi) = self.range(d);
            let v = if d < 3 { v } else { wrap_angle(v) };
            let f = ((v - lo) / (hi - lo) * bins[d] as f64).floor();
            out[d] = f.clamp(0.0, (bins[d] - 1) as f64) as usize;
        }
        out[6] = match keypose.gripper {
            Gripper::Close => 0,
            Gripper::Open => 1,
        };
        Ok(out)
    }

    /// The values a set of bins stands for, in [`ACTION_NAMES`]' order: every bin at its
    /// centre (x, y, z in m; roll, pitch, yaw in rad), the gripper as its bin (0 close, 1
    /// open).
    pub fn values(&self, bins: &Bins) -> Result<[f64; ACTION_DIMS], ActionError> {
        let counts = self.bins();
        for d in 0..ACTION_DIMS {
            if bins[d] >= counts[d] {
                return Err(ActionError::BinOutOfRange {
                    dimension: ACTION_NAMES[d],
                    bin: bins[d],
                    bins: counts[d],
                });
            }
        }
        Ok(std::array::from_fn(|d| {
            if d == ACTION_DIMS - 1 {
                return bins[d] as f64;
            }
            let (lo, hi) = self.range(d);
            lo + (bins[d] as f64 + 0.5) * (hi - lo) / counts[d] as f64
        }))
    }

    /// The keypose a set of bins stands for (every bin at its centre).
    pub fn continuous(&self, bins: &Bins) -> Result<Keypose, ActionError> {
        Ok(Keypose::from_values(&self.values(bins)?))
    }
}

/// Wraps an angle to `[-π, π)`.
fn wrap_angle(a: f64) -> f64 {
    let two_pi = 2.0 * std::f64::consts::PI;
    let w = (a + std::f64::consts::PI).rem_euclid(two_pi) - std::f64::consts::PI;
    if w >= std::f64::consts::PI {
        w - two_pi
    } else {
        w
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};

    fn runner(cases: u32, seed: u8) -> TestRunner {
        TestRunner::new_with_rng(
            Config {
                cases,
                ..Config::default()
            },
            TestRng::from_seed(RngAlgorithm::ChaCha, &[seed; 32]),
        )
    }

    /// Inside the box, the round trip is within the documented quantisation bounds, and
    /// discretising a bin's centre gives the bin back.
    #[test]
    fn quantisation_error_is_within_the_documented_bounds() {
        let space = ActionSpace::default();
        let h = space.half_widths();
        assert!((h[0] - 0.003).abs() < 1e-12 && (h[1] - 0.005).abs() < 1e-12);
        assert!((h[3] - 2.5f64.to_radians()).abs() < 1e-12);
        use std::f64::consts::{FRAC_PI_2, PI};
        let strategy = (
            0.2..0.8f64,
            -0.5..0.5f64,
            0.0..0.5f64,
            -PI..PI,
            -FRAC_PI_2 + 1e-6..FRAC_PI_2 - 1e-6,
            -PI..PI,
            any::<bool>(),
        );
        runner(20_000, 7)
            .run(&strategy, |(x, y, z, r, p, w, open)| {
                let k = Keypose {
                    pose: IsometryMatrix3::from_parts(
                        Translation3::new(x, y, z),
                        Rotation3::from_euler_angles(r, p, w),
                    ),
                    gripper: if open { Gripper::Open } else { Gripper::Close },
                };
                let bins = space.discretise(&k).unwrap();
                let back = space.continuous(&bins).unwrap();
                let e = back.pose.translation.vector - k.pose.translation.vector;
                for d in 0..3 {
                    prop_assert!(e[d].abs() <= h[d] + 1e-12, "{d}: {}", e[d]);
                }
                let angle = back.pose.rotation.angle_to(&k.pose.rotation);
                prop_assert!(angle <= h[3] + h[4] + h[5] + 1e-9, "{angle}");
                prop_assert_eq!(back.gripper, k.gripper);
                prop_assert_eq!(space.discretise(&back).unwrap(), bins);
                Ok(())
            })
            .unwrap();
    }

    #[test]
    fn out_of_box_positions_clamp_and_bad_input_is_typed() {
        let space = ActionSpace::default();
        let far = Keypose {
            pose: IsometryMatrix3::translation(5.0, -5.0, -1.0),
            gripper: Gripper::Close,
        };
        let bins = space.discretise(&far).unwrap();
        assert_eq!(&bins[..3], &[99, 0, 0]);
        let nan = Keypose {
            pose: IsometryMatrix3::translation(f64::NAN, 0.0, 0.0),
            gripper: Gripper::Close,
        };
        assert_eq!(
            space.discretise(&nan),
            Err(ActionError::NotFinite { dimension: "x" })
        );
        let mut bad = bins;
        bad[3] = 72;
        assert!(matches!(
            space.continuous(&bad),
            Err(ActionError::BinOutOfRange {
                dimension: "roll",
                bin: 72,
                bins: 72
            })
        ));
        let broken = ActionSpace {
            position_bins: [0, 1, 1],
            ..ActionSpace::default()
        };
        assert!(broken.validate().is_err());
        assert!(space.validate().is_ok());
    }

    #[test]
    fn angles_wrap_into_the_rotation_range() {
        for a in [-7.0, -3.2, -3.1, 0.0, 3.1, 3.2, 7.0, std::f64::consts::PI] {
            let w = wrap_angle(a);
            assert!(
                (-std::f64::consts::PI..std::f64::consts::PI).contains(&w),
                "{a} -> {w}"
            );
            assert!(
                ((w - a) / (2.0 * std::f64::consts::PI)).fract().abs() < 1e-9
                    || ((w - a) / (2.0 * std::f64::consts::PI)).fract().abs() > 1.0 - 1e-9
            );
        }
    }
}
