//! The simulation's errors and the input checks that raise them.

/// Errors of the simulation.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SimError {
    /// An option out of range.
    #[error("invalid option: {0}")]
    Options(String),
    /// A configuration or command of the wrong length or not finite.
    #[error("{what}: {reason}")]
    BadInput {
        /// Which input.
        what: &'static str,
        /// What is wrong.
        reason: String,
    },
    /// The model cannot be simulated (e.g. a link without mass that a joint moves).
    #[error("model: {0}")]
    Model(String),
    /// The state became NaN or exploded.
    #[error("the simulation diverged at t = {t:.4} s: {what}")]
    Diverged {
        /// Simulated time.
        t: f64,
        /// What was found.
        what: String,
    },
}

/// `v` has `n` finite values; otherwise a [`SimError::BadInput`] naming `what`.
pub(crate) fn check_vector(what: &'static str, v: &[f64], n: usize) -> Result<(), SimError> {
    if v.len() != n {
        return Err(SimError::BadInput {
            what,
            reason: format!("{} values, the model has {n}", v.len()),
        });
    }
    if let Some(i) = v.iter().position(|x| !x.is_finite()) {
        return Err(SimError::BadInput {
            what,
            reason: format!("value {i} is not finite"),
        });
    }
    Ok(())
}
