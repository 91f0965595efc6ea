//! Estimators: recursive least squares for the load-model parameters (thesis 6.1.3) and the
//! endpoint force from cylinder pressures (6.6).

mod force;
mod rls;

pub use force::{
    DEFAULT_CONDITION_LIMIT, DEFAULT_MAX_DAMPING, EndpointForce, ForceError, ForceEstimator,
    ForceFlags,
};
pub use rls::{Prior, Rls, RlsConfig, RlsError, RlsStats, RlsUpdate};
