//! Recursive least squares for a model `τ = Y·θ` with N outputs and P parameters, as the
//! thesis identified the static link parameters (6.1.3): a batch fit of the first samples,
//! then one update per sample, residuals used to find and skip bad data.
//!
//! The covariance is kept in U-D form, `Σ = U·D·Uᵀ` with U unit upper triangular and D
//! diagonal, updated one output row at a time by Bierman's algorithm, so it stays symmetric
//! positive definite by construction. Rows are whitened by the noise scale of their output,
//! so Σ is the parameter covariance. Forgetting `Σ ← Σ/λ` per accepted sample, with each
//! D entry capped against wind-up.
//!
//! The noise scale σ of each output starts from the batch (1.4826·MAD) and then (unless
//! `track_noise` is off) follows the
//! running median of the a-priori |innovation| of every sample, accepted or not:
//! `σ ← σ·exp(±η)` as `|e|` is above or below `0.6745·σ`. The sign test is robust to the
//! outliers themselves, and a batch taken while the data were quieter than later (slow start
//! of a motion, unmodelled dynamics) cannot freeze the estimate by rejecting all that follows.

use nalgebra::{SMatrix, SVector};

/// Step η of the noise-scale median tracker (per sample, in log σ).
const NOISE_SCALE_STEP: f64 = 0.01;
/// The median of |e| over σ for Gaussian noise.
const MEDIAN_ABS_OVER_STD: f64 = 0.674_49;

/// Settings of [`Rls`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RlsConfig {
    /// λ in (0, 1]: 1 weighs all samples alike; 0.999 forgets with a memory of ~1000.
    pub forgetting_factor: f64,
    /// Samples in the initial batch fit (the thesis used 50).
    pub batch_samples: usize,
    /// A sample is rejected when an output's innovation exceeds this many standard
    /// deviations of its prediction.
    pub outlier_threshold: f64,
    /// Largest D entry (a parameter variance), against covariance wind-up.
    pub max_variance: f64,
    /// The noise scales follow the running median innovation after the batch (for outlier
    /// rejection on data whose noise changes); `false` keeps the batch's scales.
    pub track_noise: bool,
    /// Smallest noise scale σ of any output, in its unit: the resolution below which a
    /// residual is not noise. Without it an output that the batch fits exactly (noise-free
    /// data, an output held at zero) gets a σ near 0, its rows a weight that swamps the
    /// others' in rounding, and every later sample is rejected.
    pub min_noise_std: f64,
}

impl Default for RlsConfig {
    fn default() -> Self {
        Self {
            forgetting_factor: 1.0,
            batch_samples: 50,
            outlier_threshold: 5.0,
            max_variance: 1e12,
            track_noise: true,
            min_noise_std: 1e-12,
        }
    }
}

/// A Gaussian prior on θ (mean, variance per parameter), for models whose parameters the
/// data cannot all determine (the dynamic model's inertial parameters).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Prior<const P: usize> {
    /// Prior mean.
    pub mean: SVector<f64, P>,
    /// Prior variance of each parameter (positive).
    pub variance: SVector<f64, P>,
}

/// What one sample did.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum RlsUpdate {
    /// Stored for the initial batch; `samples` held so far.
    Collected {
        /// Samples held.
        samples: usize,
    },
    /// The batch fit ran; `rejected` of its samples were outliers.
    Initialised {
        /// Batch samples rejected as outliers.
        rejected: usize,
    },
    /// Used for an update.
    Accepted,
    /// Skipped as bad data: its largest normalised innovation (infinite for NaN input).
    Rejected {
        /// |innovation| / predicted standard deviation.
        normalized_residual: f64,
    },
}

/// Why the estimator cannot proceed.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum RlsError {
    /// The batch does not determine every parameter (too little excitation); the batch is
    /// discarded and collection starts again.
    #[error(
        "the first {samples} samples do not determine all {parameters} parameters (too little excitation)"
    )]
    NotExcited {
        /// Samples in the batch.
        samples: usize,
        /// Parameters.
        parameters: usize,
    },
    /// A configuration value out of range.
    #[error("invalid configuration: {0}")]
    InvalidConfig(&'static str),
}

/// Residual statistics of the accepted samples (a-priori innovations), per output.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RlsStats<const N: usize> {
    /// Samples used for updates (batch samples included).
    pub accepted: usize,
    /// Samples skipped as bad data (batch outliers included).
    pub rejected: usize,
    /// Root-mean-square innovation per output, in output units.
    pub rms_residual: SVector<f64, N>,
    /// Largest |innovation| per output.
    pub max_residual: SVector<f64, N>,
    /// The noise scale σ per output that whitens the rows.
    pub noise_std: SVector<f64, N>,
}

/// Recursive least squares with U-D covariance, forgetting, batch start and outlier
/// rejection. Allocation-free after construction.
#[derive(Clone, Debug)]
pub struct Rls<const N: usize, const P: usize> {
    config: RlsConfig,
    prior: Option<Prior<P>>,
    batch: Vec<(SMatrix<f64, N, P>, SVector<f64, N>)>,
    scratch: Vec<f64>,
    outlier: Vec<bool>,
    initialised: bool,
    estimate: SVector<f64, P>,
    u: SMatrix<f64, P, P>,
    d: SVector<f64, P>,
    noise_std: SVector<f64, N>,
    /// Floor of σ per output: 1e-9 of the batch's RMS output (the precision of noise-free
    /// data), at least `min_noise_std`.
    noise_floor: SVector<f64, N>,
    accepted: usize,
    rejected: usize,
    residual_sum_sq: SVector<f64, N>,
    residual_count: SVector<f64, N>,
    max_residual: SVector<f64, N>,
}

/// A row carries information when it is not all zeros.
fn informative<const P: usize>(row: &nalgebra::RowSVector<f64, P>) -> bool {
    row.iter().any(|v| *v != 0.0)
}

impl<const N: usize, const P: usize> Rls<N, P> {
    /// A new estimator; `prior` regularises the batch fit and the covariance.
    pub fn new(config: RlsConfig, prior: Option<Prior<P>>) -> Result<Self, RlsError> {
        if !(config.forgetting_factor > 0.0 && config.forgetting_factor <= 1.0) {
            return Err(RlsError::InvalidConfig(
                "forgetting factor must be in (0, 1]",
            ));
        }
        if config.batch_samples == 0 {
            return Err(RlsError::InvalidConfig(
                "the batch needs at least one sample",
            ));
        }
        if !(config.outlier_threshold > 0.0 && config.max_variance > 0.0) {
            return Err(RlsError::InvalidConfig(
                "outlier threshold and variance cap must be positive",
            ));
        }
        if let Some(prior) = &prior
            && !prior.variance.iter().all(|v| *v > 0.0 && v.is_finite())
        {
            return Err(RlsError::InvalidConfig(
                "prior variances must be positive and finite",
            ));
        }
        Ok(Self {
            config,
            prior,
            batch: Vec::with_capacity(config.batch_samples),
            scratch: Vec::with_capacity(config.batch_samples),
            outlier: Vec::with_capacity(config.batch_samples),
            initialised: false,
            estimate: prior.map_or_else(SVector::zeros, |p| p.mean),
            u: SMatrix::identity(),
            d: prior.map_or_else(|| SVector::repeat(config.max_variance), |p| p.variance),
            noise_std: SVector::repeat(1.0),
            noise_floor: SVector::repeat(config.min_noise_std),
            accepted: 0,
            rejected: 0,
            residual_sum_sq: SVector::zeros(),
            residual_count: SVector::zeros(),
            max_residual: SVector::zeros(),
        })
    }

    /// θ̂.
    pub fn estimate(&self) -> &SVector<f64, P> {
        &self.estimate
    }

    /// `true` once the batch fit has run.
    pub fn is_initialised(&self) -> bool {
        self.initialised
    }

    /// diag(Σ) = diag(U·D·Uᵀ): `Σᵢᵢ = Σ_{k≥i} Uᵢₖ²·Dₖ`.
    pub fn covariance_diagonal(&self) -> SVector<f64, P> {
        SVector::from_fn(|i, _| {
            (i..P)
                .map(|k| self.u[(i, k)] * self.u[(i, k)] * self.d[k])
                .sum()
        })
    }

    /// Σ = U·D·Uᵀ.
    pub fn covariance(&self) -> SMatrix<f64, P, P> {
        self.u * SMatrix::from_diagonal(&self.d) * self.u.transpose()
    }

    /// The D factor (all entries positive).
    pub fn d_factor(&self) -> &SVector<f64, P> {
        &self.d
    }

    /// Residual statistics so far.
    pub fn stats(&self) -> RlsStats<N> {
        RlsStats {
            accepted: self.accepted,
            rejected: self.rejected,
            rms_residual: self.residual_sum_sq.zip_map(&self.residual_count, |s, n| {
                if n > 0.0 { (s / n).sqrt() } else { 0.0 }
            }),
            max_residual: self.max_residual,
            noise_std: self.noise_std,
        }
    }

    /// Resets the covariance to `diag(variance)` (U = I), e.g. after the machine changes;
    /// the estimate is kept.
    pub fn reset_covariance(&mut self, variance: &SVector<f64, P>) {
        self.u = SMatrix::identity();
        self.d = variance.map(|v| v.clamp(f64::MIN_POSITIVE, self.config.max_variance));
    }

    /// Feeds one sample: regressor Y and measured outputs τ.
    pub fn update(
        &mut self,
        y: &SMatrix<f64, N, P>,
        tau: &SVector<f64, N>,
    ) -> Result<RlsUpdate, RlsError> {
        if !(y.iter().all(|v| v.is_finite()) && tau.iter().all(|v| v.is_finite())) {
            self.rejected += 1;
            return Ok(RlsUpdate::Rejected {
                normalized_residual: f64::INFINITY,
            });
        }
        if !self.initialised {
            self.batch.push((*y, *tau));
            if self.batch.len() < self.config.batch_samples {
                return Ok(RlsUpdate::Collected {
                    samples: self.batch.len(),
                });
            }
            return self.initialise();
        }
        // Outlier test on a-priori innovations, before the sample changes the estimate; then
        // the noise scales move towards the median innovation.
        let mut worst = 0.0f64;
        let mut pending_scale = SVector::<f64, N>::repeat(1.0);
        for j in 0..N {
            let row = y.row(j).into_owned();
            if !informative(&row) {
                continue;
            }
            let whitened = row.transpose() / self.noise_std[j];
            let f = self.u.transpose() * whitened;
            let predicted_var = 1.0 + f.component_mul(&f).dot(&self.d);
            let innovation = (tau[j] - (row * self.estimate)[0]) / self.noise_std[j];
            worst = worst.max(innovation.abs() / predicted_var.sqrt());
            let step = if innovation.abs() > MEDIAN_ABS_OVER_STD {
                NOISE_SCALE_STEP
            } else {
                -NOISE_SCALE_STEP
            };
            pending_scale[j] = step.exp();
        }
        if self.config.track_noise {
            for j in 0..N {
                self.noise_std[j] = (self.noise_std[j] * pending_scale[j]).max(self.noise_floor[j]);
            }
        }
        if worst > self.config.outlier_threshold {
            self.rejected += 1;
            return Ok(RlsUpdate::Rejected {
                normalized_residual: worst,
            });
        }
        self.d /= self.config.forgetting_factor;
        for j in 0..N {
            let row = y.row(j).into_owned();
            if !informative(&row) {
                continue;
            }
            let innovation = tau[j] - (row * self.estimate)[0];
            self.record_residual(j, innovation);
            self.bierman(
                &(row.transpose() / self.noise_std[j]),
                innovation / self.noise_std[j],
            );
        }
        for v in self.d.iter_mut() {
            *v = v.min(self.config.max_variance);
        }
        self.accepted += 1;
        Ok(RlsUpdate::Accepted)
    }

    fn record_residual(&mut self, j: usize, innovation: f64) {
        self.residual_sum_sq[j] += innovation * innovation;
        self.residual_count[j] += 1.0;
        self.max_residual[j] = self.max_residual[j].max(innovation.abs());
    }

    /// Bierman's scalar update for a whitened row h (unit noise variance) and innovation e:
    /// with `f = Uᵀh`, `v = D∘f`, `α₀ = 1`, `αⱼ = αⱼ₋₁ + fⱼvⱼ`, it sets `Dⱼ ← Dⱼ·αⱼ₋₁/αⱼ` and
    /// updates U column by column; the gain is `K = b/α_P` and `θ ← θ + K·e`.
    fn bierman(&mut self, h: &SVector<f64, P>, innovation: f64) {
        let f = self.u.transpose() * h;
        let v = self.d.component_mul(&f);
        let mut gain = SVector::<f64, P>::zeros();
        let mut alpha = 1.0;
        for j in 0..P {
            let beta = alpha;
            alpha += v[j] * f[j];
            let lambda = -f[j] / beta;
            self.d[j] *= beta / alpha;
            for i in 0..j {
                let u_ij = self.u[(i, j)];
                self.u[(i, j)] = u_ij + gain[i] * lambda;
                gain[i] += v[j] * u_ij;
            }
            gain[j] = v[j];
        }
        self.estimate += gain * (innovation / alpha);
    }

    /// Batch fit of the collected samples, as sequential Bierman updates from the prior (or
    /// from a diffuse start, D = the variance cap, without one) — no normal equations, so no
    /// squared conditioning. Four passes: the first unweighted, each later one with robust
    /// noise scales (1.4826·MAD of the previous pass's residuals per output) and without the
    /// samples whose residual exceeded the threshold. Without a prior, the data must cut every
    /// parameter's variance at least a hundredfold below the diffuse start, else some
    /// direction is not excited (the regressor rows do not span it).
    fn initialise(&mut self) -> Result<RlsUpdate, RlsError> {
        let samples = self.batch.len();
        self.outlier.clear();
        self.outlier.resize(samples, false);
        self.noise_std = SVector::repeat(1.0);
        self.noise_floor = SVector::repeat(self.config.min_noise_std);
        for pass in 0..4 {
            if pass > 0 {
                let theta = self.estimate;
                self.noise_std = self.noise_scales(&theta);
                for (flag, (y, tau)) in self.outlier.iter_mut().zip(&self.batch) {
                    let e = tau - y * theta;
                    *flag = (0..N).any(|j| {
                        informative(&y.row(j).into_owned())
                            && e[j].abs() > self.config.outlier_threshold * self.noise_std[j]
                    });
                }
            }
            self.batch_pass();
        }
        let excited = self.prior.is_some()
            || self
                .covariance_diagonal()
                .iter()
                .all(|v| *v < 1e-2 * self.config.max_variance);
        if !excited || !self.estimate.iter().all(|v| v.is_finite()) {
            self.batch.clear();
            return Err(RlsError::NotExcited {
                samples,
                parameters: P,
            });
        }
        let rejected = self.outlier.iter().filter(|o| **o).count();
        for k in 0..samples {
            if self.outlier[k] {
                continue;
            }
            let (y, tau) = self.batch[k];
            let e = tau - y * self.estimate;
            for j in 0..N {
                if informative(&y.row(j).into_owned()) {
                    self.record_residual(j, e[j]);
                }
            }
        }
        self.accepted += samples - rejected;
        self.rejected += rejected;
        self.batch.clear();
        self.initialised = true;
        Ok(RlsUpdate::Initialised { rejected })
    }

    /// One pass over the kept batch samples from the prior (or the diffuse start).
    fn batch_pass(&mut self) {
        self.u = SMatrix::identity();
        match self.prior {
            Some(prior) => {
                self.estimate = prior.mean;
                self.d = prior.variance;
            }
            None => {
                self.estimate = SVector::zeros();
                self.d = SVector::repeat(self.config.max_variance);
            }
        }
        for k in 0..self.batch.len() {
            if self.outlier[k] {
                continue;
            }
            let (y, tau) = self.batch[k];
            for j in 0..N {
                let row = y.row(j).into_owned();
                if informative(&row) {
                    let innovation = tau[j] - (row * self.estimate)[0];
                    self.bierman(
                        &(row.transpose() / self.noise_std[j]),
                        innovation / self.noise_std[j],
                    );
                }
            }
        }
    }

    /// 1.4826·median |residual| per output over the batch, floored at 1e-9 of the output's
    /// RMS (noise-free data) and `min_noise_std`.
    fn noise_scales(&mut self, theta: &SVector<f64, P>) -> SVector<f64, N> {
        let mut out = SVector::<f64, N>::repeat(1.0);
        for j in 0..N {
            self.scratch.clear();
            let mut sum_sq = 0.0;
            for (y, tau) in &self.batch {
                if informative(&y.row(j).into_owned()) {
                    self.scratch.push((tau[j] - (y.row(j) * theta)[0]).abs());
                    sum_sq += tau[j] * tau[j];
                }
            }
            if self.scratch.is_empty() {
                continue;
            }
            self.scratch.sort_unstable_by(f64::total_cmp);
            let median = self.scratch[self.scratch.len() / 2];
            let rms = (sum_sq / self.scratch.len() as f64).sqrt();
            self.noise_floor[j] = (1e-9 * rms).max(self.config.min_noise_std);
            out[j] = (1.4826 * median).max(self.noise_floor[j]);
        }
        out
    }
}
