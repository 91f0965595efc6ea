//! What the machine's transducers report: resolvers quantised, pressure transducers with
//! noise and offset, and injectable faults (stuck, NaN, dropout, spike) for the reliability
//! tests. Deterministic for a seed.

/// A transducer.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Channel {
    /// The resolver of joint i.
    Joint(usize),
    /// A pressure transducer of joint i: side 0 head (port A), 1 rod (port B).
    Pressure(usize, usize),
}

/// How a transducer fails.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum FaultKind {
    /// Holds the last good value.
    Stuck,
    /// Reads NaN.
    NotANumber,
    /// Reads zero (a broken wire).
    Dropout,
    /// Adds `amplitude` on about one sample in fifty, and on the first.
    Spike {
        /// Size of the spike (rad or Pa).
        amplitude: f64,
    },
}

/// A fault on one channel over a time window.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Fault {
    /// The channel.
    pub channel: Channel,
    /// What it does.
    pub kind: FaultKind,
    /// From, s.
    pub start_s: f64,
    /// Until, s.
    pub end_s: f64,
}

/// SplitMix64: small, fast, deterministic; normals by Box–Muller, both of each pair used.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Rng {
    state: u64,
    /// The second normal of the last Box–Muller pair, not yet drawn.
    spare: Option<f64>,
}

impl Rng {
    /// The generator of `seed`.
    pub fn new(seed: u64) -> Self {
        Self {
            state: seed,
            spare: None,
        }
    }

    /// Uniform in [0, 1).
    pub fn uniform(&mut self) -> f64 {
        self.state = self.state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Standard normal: Box–Muller, `r = √(−2 ln a)`, the pair `(r cos 2πb, r sin 2πb)`
    /// given out one at a time.
    pub fn normal(&mut self) -> f64 {
        if let Some(z) = self.spare.take() {
            return z;
        }
        let (a, b) = (self.uniform().max(1e-300), self.uniform());
        let r = (-2.0 * a.ln()).sqrt();
        let (sin, cos) = crate::trig::sin_cos(std::f64::consts::TAU * b);
        self.spare = Some(r * sin);
        r * cos
    }
}

/// The sensor models of an N-joint machine.
#[derive(Clone, Debug, PartialEq)]
pub struct Sensors<const N: usize> {
    /// Resolver step, rad (16 bits per turn by default).
    pub resolver_step_rad: f64,
    /// Pressure noise, standard deviation, Pa.
    pub pressure_noise_pa: f64,
    /// Offsets per transducer, Pa.
    pub pressure_offset_pa: [[f64; 2]; N],
    /// Faults.
    pub faults: Vec<Fault>,
    rng: Rng,
    last_joints: [f64; N],
    last_pressures: [[f64; 2]; N],
    started: bool,
}

impl<const N: usize> Sensors<N> {
    /// 16-bit resolvers, 0.05 MPa noise, offsets up to ±0.1 MPa drawn from `seed`.
    pub fn new(seed: u64) -> Self {
        let mut rng = Rng::new(seed);
        let pressure_offset_pa =
            std::array::from_fn(|_| [0.2e6 * (rng.uniform() - 0.5), 0.2e6 * (rng.uniform() - 0.5)]);
        Self {
            resolver_step_rad: std::f64::consts::TAU / 65536.0,
            pressure_noise_pa: 0.05e6,
            pressure_offset_pa,
            faults: Vec::new(),
            rng,
            last_joints: [0.0; N],
            last_pressures: [[0.0; 2]; N],
            started: false,
        }
    }

    /// Ideal sensors: no quantisation, noise or offset.
    pub fn ideal() -> Self {
        Self {
            resolver_step_rad: 0.0,
            pressure_noise_pa: 0.0,
            pressure_offset_pa: [[0.0; 2]; N],
            ..Self::new(0)
        }
    }

    fn fault(&self, channel: Channel, t: f64) -> Option<FaultKind> {
        self.faults
            .iter()
            .find(|f| f.channel == channel && t >= f.start_s && t < f.end_s)
            .map(|f| f.kind)
    }

    fn apply(&mut self, channel: Channel, t: f64, value: f64, last: f64) -> f64 {
        match self.fault(channel, t) {
            None => value,
            Some(FaultKind::Stuck) => last,
            Some(FaultKind::NotANumber) => f64::NAN,
            Some(FaultKind::Dropout) => 0.0,
            Some(FaultKind::Spike { amplitude }) => {
                let first = self
                    .faults
                    .iter()
                    .any(|f| f.channel == channel && (t - f.start_s).abs() < 1e-9);
                if first || self.rng.uniform() < 0.02 {
                    value + amplitude
                } else {
                    value
                }
            }
        }
    }

    /// The readings at time `t_s` of the true joints and pressures.
    pub fn measure(
        &mut self,
        t_s: f64,
        joints_rad: &[f64; N],
        pressures_pa: &[[f64; 2]; N],
    ) -> ([f64; N], [[f64; 2]; N]) {
        if !self.started {
            self.last_joints = *joints_rad;
            self.last_pressures = *pressures_pa;
            self.started = true;
        }
        let mut joints = [0.0; N];
        let mut pressures = [[0.0; 2]; N];
        for j in 0..N {
            let q = if self.resolver_step_rad > 0.0 {
                (joints_rad[j] / self.resolver_step_rad).round() * self.resolver_step_rad
            } else {
                joints_rad[j]
            };
            joints[j] = self.apply(Channel::Joint(j), t_s, q, self.last_joints[j]);
            for side in 0..2 {
                let noise = if self.pressure_noise_pa > 0.0 {
                    self.pressure_noise_pa * self.rng.normal()
                } else {
                    0.0
                };
                let p = pressures_pa[j][side] + self.pressure_offset_pa[j][side] + noise;
                pressures[j][side] = self.apply(
                    Channel::Pressure(j, side),
                    t_s,
                    p,
                    self.last_pressures[j][side],
                );
            }
        }
        for j in 0..N {
            if joints[j].is_finite() {
                self.last_joints[j] = joints[j];
            }
            for side in 0..2 {
                if pressures[j][side].is_finite() {
                    self.last_pressures[j][side] = pressures[j][side];
                }
            }
        }
        (joints, pressures)
    }
}
