//! One hydraulic actuator as the machine has it: a closed-centre proportional valve with
//! first-order spool dynamics metering supply → one chamber and the other → tank by the
//! orifice law `Q = K·u·√Δp` (`K = Q_rated/√Δp_rated`, i.e. C_d·w·x·√(2/ρ) at full opening),
//! two chambers whose pressures follow `ṗ = β/V·(Q − A·ẋ − Q_leak − Q_relief)`, port reliefs,
//! cross-port leakage, rod friction and end stops; or the swing motor with the same valve and
//! two ports.

use crate::hydraulics::{Actuator, LinkageError};
use crate::machine::{HydraulicCircuit, ValveDrive};

/// Below this pressure drop the orifice flow is taken laminar (linear), Pa: keeps `∂Q/∂Δp`
/// finite at Δp = 0.
const LAMINAR_DROP_PA: f64 = 2e5;
/// Relief valve conductance above its setting, m³/s per Pa (passes ~5 L/s per MPa override).
const RELIEF_CONDUCTANCE: f64 = 5e-9;
/// End-stop stiffness and damping at the rod, N/m and N·s/m.
const END_STOP: (f64, f64) = (5e7, 5e5);
/// Velocity scale of the smoothed Coulomb friction, m/s or rad/s.
const FRICTION_SMOOTHING: f64 = 0.005;

/// `sgn(Δp)·√|Δp|`, linear (with matching slope) below the laminar drop.
fn orifice(drop_pa: f64) -> (f64, f64) {
    let a = drop_pa.abs();
    if a < LAMINAR_DROP_PA {
        let slope = 1.0 / LAMINAR_DROP_PA.sqrt();
        (drop_pa * slope, slope)
    } else {
        (drop_pa.signum() * a.sqrt(), 0.5 / a.sqrt())
    }
}

/// The state of one actuator's hydraulics.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ActuatorState {
    /// Head-side (port A) pressure, Pa.
    pub pressure_a_pa: f64,
    /// Rod-side (port B) pressure, Pa.
    pub pressure_b_pa: f64,
    /// Spool position, −1 … 1 (positive: supply to A).
    pub spool: f64,
}

/// What drives the joint: areas and volumes of the cylinder(s), or the motor's displacement.
#[derive(Clone, Debug, PartialEq)]
enum Displacement {
    Cylinder {
        head_area_m2: f64,
        rod_area_m2: f64,
        min_length_m: f64,
        max_length_m: f64,
    },
    Motor {
        displacement_m3_per_rad: f64,
    },
}

/// One actuator with its valve, in the state it is in.
#[derive(Clone, Debug, PartialEq)]
pub struct HydraulicActuator {
    actuator: Actuator,
    displacement: Displacement,
    drive: ValveDrive,
    circuit: HydraulicCircuit,
    valve_coefficient: f64,
    /// The state.
    pub state: ActuatorState,
}

/// Loads on the joint from one actuator at one instant.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ActuatorOutput {
    /// Torque on the joint, N·m.
    pub joint_torque_nm: f64,
    /// dl/dθ (m/rad) for a cylinder, the joint-side displacement (m³/rad) for a motor.
    pub ratio: f64,
}

impl HydraulicActuator {
    /// An actuator at rest with both chambers at `initial_pa` (a starting guess; see
    /// [`Self::balance`]).
    pub fn new(
        actuator: &Actuator,
        drive: ValveDrive,
        circuit: HydraulicCircuit,
        initial_pa: f64,
    ) -> Self {
        let displacement = match actuator {
            Actuator::SwingMotor {
                displacement_m3_per_rad,
                gear_ratio,
            } => Displacement::Motor {
                displacement_m3_per_rad: displacement_m3_per_rad * gear_ratio,
            },
            Actuator::Cylinder { cylinder, .. } => Displacement::Cylinder {
                head_area_m2: cylinder.head_area_m2 * f64::from(cylinder.count),
                rod_area_m2: cylinder.rod_area_m2 * f64::from(cylinder.count),
                min_length_m: cylinder.min_length_m,
                max_length_m: cylinder.max_length_m,
            },
        };
        Self {
            actuator: actuator.clone(),
            displacement,
            drive,
            circuit,
            valve_coefficient: drive.rated_flow_m3_per_s / drive.rated_drop_pa.sqrt(),
            state: ActuatorState {
                pressure_a_pa: initial_pa,
                pressure_b_pa: initial_pa,
                spool: 0.0,
            },
        }
    }

    /// Sets the chamber pressures that hold `torque_nm` at `theta_rad` with the low side at
    /// `low_pa` (a machine at rest under load).
    pub fn balance(
        &mut self,
        theta_rad: f64,
        torque_nm: f64,
        low_pa: f64,
    ) -> Result<(), LinkageError> {
        let [a, b] = self
            .actuator
            .pressures_for_torque(theta_rad, torque_nm, low_pa)?;
        self.state.pressure_a_pa = a;
        self.state.pressure_b_pa = b;
        Ok(())
    }

    /// The joint torque (pressures, friction and end stops) at joint angle and rate.
    pub fn output(
        &self,
        theta_rad: f64,
        rate_rad_per_s: f64,
    ) -> Result<ActuatorOutput, LinkageError> {
        let s = &self.state;
        let d = &self.drive;
        match (&self.displacement, &self.actuator) {
            (
                Displacement::Motor {
                    displacement_m3_per_rad,
                },
                _,
            ) => {
                let friction = d.viscous_friction * rate_rad_per_s
                    + d.coulomb_friction * (rate_rad_per_s / FRICTION_SMOOTHING).tanh();
                Ok(ActuatorOutput {
                    joint_torque_nm: (s.pressure_a_pa - s.pressure_b_pa) * displacement_m3_per_rad
                        - friction,
                    ratio: *displacement_m3_per_rad,
                })
            }
            (
                Displacement::Cylinder {
                    head_area_m2,
                    rod_area_m2,
                    min_length_m,
                    max_length_m,
                },
                Actuator::Cylinder { linkage, .. },
            ) => {
                let g = linkage.geometry(theta_rad)?;
                let rod_speed = g.dl_dtheta_m_per_rad * rate_rad_per_s;
                let mut force = s.pressure_a_pa * head_area_m2
                    - s.pressure_b_pa * rod_area_m2
                    - d.viscous_friction * rod_speed
                    - d.coulomb_friction * (rod_speed / FRICTION_SMOOTHING).tanh();
                let (k, c) = END_STOP;
                if g.length_m < *min_length_m {
                    force += k * (min_length_m - g.length_m) - c * rod_speed.min(0.0);
                } else if g.length_m > *max_length_m {
                    force -= k * (g.length_m - max_length_m) + c * rod_speed.max(0.0);
                }
                Ok(ActuatorOutput {
                    joint_torque_nm: force * g.dl_dtheta_m_per_rad,
                    ratio: g.dl_dtheta_m_per_rad,
                })
            }
            (Displacement::Cylinder { .. }, Actuator::SwingMotor { .. }) => Ok(ActuatorOutput {
                joint_torque_nm: 0.0,
                ratio: 0.0,
            }),
        }
    }

    /// Advances spool and chamber pressures by `dt_s` with the valve commanded to `spool_command`
    /// (−1 … 1) while the joint moves at `rate_rad_per_s` with ratio `ratio` (from
    /// [`Self::output`]) at joint angle `theta_rad`. Linearly implicit in each pressure (the
    /// orifice, relief and leakage terms), so the fast valve–chamber poles stay stable.
    pub fn advance(
        &mut self,
        spool_command: f64,
        theta_rad: f64,
        rate_rad_per_s: f64,
        ratio: f64,
        dt_s: f64,
    ) {
        let d = self.drive;
        let c = self.circuit;
        let command = spool_command.clamp(-1.0, 1.0);
        self.state.spool +=
            (command - self.state.spool) * (dt_s / d.spool_time_constant_s).min(1.0);
        let u = self.state.spool;
        let (u_plus, u_minus) = (u.max(0.0), (-u).max(0.0));
        let (volume_a, volume_b, flow_a, flow_b) = match self.displacement {
            Displacement::Motor { .. } => {
                let swept = ratio * rate_rad_per_s;
                (d.dead_volume_m3, d.dead_volume_m3, swept, -swept)
            }
            Displacement::Cylinder {
                head_area_m2,
                rod_area_m2,
                min_length_m,
                max_length_m,
            } => {
                let length = match &self.actuator {
                    Actuator::Cylinder { linkage, .. } => linkage
                        .geometry(theta_rad)
                        .map_or(min_length_m, |g| g.length_m),
                    Actuator::SwingMotor { .. } => min_length_m,
                };
                let stroke = (length - min_length_m).clamp(0.0, max_length_m - min_length_m);
                let rod_speed = ratio * rate_rad_per_s;
                (
                    d.dead_volume_m3 + head_area_m2 * stroke,
                    d.dead_volume_m3 + rod_area_m2 * (max_length_m - min_length_m - stroke),
                    head_area_m2 * rod_speed,
                    -rod_area_m2 * rod_speed,
                )
            }
        };
        let k = self.valve_coefficient;
        let leak = d.leakage_m3_per_s_per_pa;
        let (pa, pb) = (self.state.pressure_a_pa, self.state.pressure_b_pa);
        // Port A: in from supply when u > 0, out to tank when u < 0.
        let step =
            |p: f64, into: f64, out_to_tank: f64, swept: f64, other: f64, volume: f64| -> f64 {
                let (q_in, dq_in) = orifice(c.supply_pressure_pa - p);
                let (q_out, dq_out) = orifice(p - c.tank_pressure_pa);
                let mut net = k * (into * q_in - out_to_tank * q_out) - swept - leak * (p - other);
                let mut slope = k * (into * dq_in + out_to_tank * dq_out) + leak;
                if p > c.relief_pressure_pa {
                    net -= RELIEF_CONDUCTANCE * (p - c.relief_pressure_pa);
                    slope += RELIEF_CONDUCTANCE;
                }
                let gain = c.bulk_modulus_pa / volume * dt_s;
                (p + gain * net / (1.0 + gain * slope)).max(0.0)
            };
        self.state.pressure_a_pa = step(pa, u_plus, u_minus, flow_a, pb, volume_a);
        self.state.pressure_b_pa = step(pb, u_minus, u_plus, flow_b, pa, volume_b);
    }

    /// The valve opening that moves the joint in `+θ`: `+1` if the spool extending the
    /// cylinder (or turning the motor forward) increases θ.
    pub fn direction(&self, theta_rad: f64) -> f64 {
        match &self.actuator {
            Actuator::SwingMotor { .. } => 1.0,
            Actuator::Cylinder { linkage, .. } => linkage
                .geometry(theta_rad)
                .map_or(1.0, |g| g.dl_dtheta_m_per_rad.signum()),
        }
    }

    /// The drive data.
    pub fn drive(&self) -> &ValveDrive {
        &self.drive
    }

    /// The load pressure: `p_A − p_B·A_B/A_A` for a cylinder (the head pressure that would
    /// give the same force), `p_A − p_B` for a motor, Pa.
    pub fn load_pressure_pa(&self) -> f64 {
        let s = &self.state;
        match self.displacement {
            Displacement::Cylinder {
                head_area_m2,
                rod_area_m2,
                ..
            } => s.pressure_a_pa - s.pressure_b_pa * rod_area_m2 / head_area_m2,
            Displacement::Motor { .. } => s.pressure_a_pa - s.pressure_b_pa,
        }
    }
}
