//! Helpers shared by the policy's test crates.

/// Feature `feature` binned onto action dimension `dim` over the unit interval.
pub fn unit_bins(feature: usize, dim: usize) -> astra_policy::config::FeatureBins {
    astra_policy::config::FeatureBins {
        feature,
        dim,
        lo: 0.0,
        hi: 1.0,
        circular: false,
    }
}
