//! Estimators: recursive least squares for the load-model parameters (thesis 6.1.3) and the
//! endpoint force from cylinder pressures (6.6).

mod force;
mod rls;

// force estimator below
pub use rls::{Prior, Rls, RlsConfig, RlsError, RlsStats, RlsUpdate};
