//! The built-in Franka Emika Panda with the Franka Hand, embedded in the binary so that
//! everything works from any directory. The files are `robots/franka_panda/panda.urdf` and its
//! sidecar `panda.toml`; their header comments give the sources of every number.

use std::sync::OnceLock;

use crate::model::RobotModel;
use crate::urdf::load;

/// The Panda URDF text.
pub const PANDA_URDF: &str = include_str!("../franka_panda/panda.urdf");
/// The Panda sidecar text.
pub const PANDA_SIDECAR: &str = include_str!("../franka_panda/panda.toml");

/// The built-in Panda model: 7 arm joints plus the left finger (the right finger mimics it),
/// so configurations have 8 values; TCP `panda_hand_tcp`; named configurations `ready`,
/// `extended`, `ready_open`.
///
/// ```
/// let panda = astra_robots::panda();
/// assert_eq!(panda.nq(), 8);
/// assert_eq!(panda.dof_limits(0).jerk, Some(7500.0));
/// ```
pub fn panda() -> RobotModel {
    static MODEL: OnceLock<RobotModel> = OnceLock::new();
    MODEL
        .get_or_init(|| {
            load(
                PANDA_URDF,
                "built-in panda.urdf",
                None,
                Some(("built-in panda.toml".into(), PANDA_SIDECAR.into())),
                &[],
            )
            .unwrap_or_else(|e| panic!("the embedded Panda description is invalid: {e}"))
        })
        .clone()
}
