//! One hydraulic actuator as the machine has it: a proportional, closed-centre,
//! post-compensated valve section on the load-sensing circuit ([`super::pump`]), two
//! chambers, port reliefs, anti-cavitation valves, cross-port leakage, friction, and — for a
//! cylinder — end-of-stroke cushions and the stops; or the swing motor with the same valve.
//!
//! * Spool: first order, `τ_s·u̇ = u_cmd − u`.
//! * Meter-in edge (pump → the chamber fed), held at the margin by its compensator and
//!   shared when the pump is short: `Q_in = K·|u|·min(s·√Δp_LS, √(p_max − p))`, never back
//!   into the pump (load-holding check), `K = Q_rated/√Δp_rated`.
//! * Meter-out edge (the other chamber → tank): `Q_out = r·K·|u|·√(p − p_t)` (laminar below
//!   [`LAMINAR_DROP_PA`]; r the drive's meter-out ratio).
//! * Chambers: `ṗ = β/V·(Q_in − Q_out − A·ẋ ∓ Q_leak − Q_relief + Q_makeup)`,
//!   `V = V_dead + A·stroke`, integrated linearly implicitly in each pressure.
//! * Port relief above `p_relief`, anti-cavitation valve from the tank line below `p_t`.
//! * Cylinder ends: over the last `c` of stroke a cushion brakes the piston
//!   (`F = −κ·A_closing·ξ·v`, ξ the depth into it, 0–1); past the end a stiff damped stop
//!   (`F = max(0, k·δ + d·δ̇)`, k and d per m² of piston).
//!
//! The joint servo is the machine's electro-hydraulic set-point controller: the spool
//! opening that passes the set-point's rate (its flow through the fed area and the
//! edge that sets the speed), plus proportional and rate feedback and dynamic pressure
//! feedback ([`HydraulicActuator::servo`]).

use super::energy::EnergyAudit;
use super::pump::Supply;
use crate::hydraulics::{Actuator, LinkageError, coulomb_sign};
use crate::machine::{HydraulicCircuit, ValveDrive};

/// Below this pressure drop the orifice flow is taken laminar (linear), Pa: keeps `∂Q/∂Δp`
/// finite at Δp = 0.
pub const LAMINAR_DROP_PA: f64 = 2e5;
/// Port-relief conductance above its setting, m³/s per Pa (passes ~5 L/s per MPa override).
const RELIEF_CONDUCTANCE: f64 = 5e-9;
/// Anti-cavitation valve conductance below the tank pressure, m³/s per Pa.
const MAKEUP_CONDUCTANCE: f64 = 5e-8;
/// Cushion: pressure in the closing chamber per m/s of piston speed at full depth, Pa·s/m
/// (20 MPa at 0.1 m/s).
pub const CUSHION_PA_S_PER_M: f64 = 2e8;
/// Stop stiffness per m² of piston, N/m per m² (2·10⁹ N/m for a 0.02 m² boom pair).
pub const STOP_STIFFNESS_PA_PER_M: f64 = 1e11;
/// Stop damping per m² of piston, N·s/m per m².
pub const STOP_DAMPING_PA_S_PER_M: f64 = 5e8;
/// `sgn(Δp)·√|Δp|` and its slope, linear (with matching slope) below the laminar drop.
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
    /// Spool position, −1 … 1 (positive: pump to A, B to tank).
    pub spool: f64,
}

/// What drives the joint: areas, stroke and cushion of the cylinder(s) (all in parallel
/// together), or the motor's displacement at the joint.
#[derive(Clone, Debug, PartialEq)]
enum Displacement {
    Cylinder {
        head_area_m2: f64,
        rod_area_m2: f64,
        min_length_m: f64,
        stroke_m: f64,
        cushion_m: f64,
    },
    Motor {
        displacement_m3_per_rad: f64,
    },
}

/// Where an actuator stands: the cylinder's stroke from fully retracted (0 for a motor) and
/// the ratio of its displacement to the joint's, dl/dθ (m/rad) or the motor's displacement
/// at the joint (m³/rad).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Stroke {
    /// l − l_min, m.
    pub stroke_m: f64,
    /// dl/dθ, m/rad, or m³/rad for a motor.
    pub ratio: f64,
}

/// One end of a cylinder's stroke.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StrokeEnd {
    /// Fully retracted.
    Retracted,
    /// Fully extended.
    Extended,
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
    /// Torque on the joint from the chamber pressures, N·m.
    pub pressure_torque_nm: f64,
    /// Torque of friction (opposing the motion), N·m.
    pub friction_torque_nm: f64,
    /// Torque of the cushions and the stops' damping, N·m.
    pub stop_damping_torque_nm: f64,
    /// Torque of the stops' springs, N·m.
    pub stop_spring_torque_nm: f64,
    /// Elastic energy in the stop now, J.
    pub stop_elastic_j: f64,
    /// The stop the cylinder presses on, if any.
    pub at_stop: Option<StrokeEnd>,
    /// dl/dθ (m/rad) for a cylinder, the joint-side displacement (m³/rad) for a motor.
    pub ratio: f64,
}

impl ActuatorOutput {
    /// Everything the actuator puts on the joint, N·m.
    pub fn joint_torque_nm(&self) -> f64 {
        self.pressure_torque_nm
            + self.friction_torque_nm
            + self.stop_damping_torque_nm
            + self.stop_spring_torque_nm
    }
}

/// The flows of one chamber over a substep, each linear in its pressure (`Q + Q'·Δp`).
#[derive(Clone, Copy, Debug, Default)]
struct ChamberFlows {
    /// Pump → chamber through the meter-in edge.
    pump: (f64, f64),
    /// Chamber → tank through the meter-out edge.
    tank: (f64, f64),
    /// Chamber → tank through the port relief.
    relief: (f64, f64),
    /// Tank line → chamber through the anti-cavitation valve.
    makeup: (f64, f64),
    /// Chamber → the other chamber (leakage).
    leak: (f64, f64),
}

impl ChamberFlows {
    /// The net flow in and its slope with the pressure, without the piston's displacement.
    fn net(&self) -> (f64, f64) {
        let terms = [
            (self.pump, 1.0),
            (self.tank, -1.0),
            (self.relief, -1.0),
            (self.makeup, 1.0),
            (self.leak, -1.0),
        ];
        terms.iter().fold((0.0, 0.0), |(q, dq), ((f, df), sign)| {
            (q + sign * f, dq + sign * df)
        })
    }

    /// Each flow at the pressure change `dp` from where they were linearised.
    fn at(&self, dp: f64) -> [f64; 5] {
        [self.pump, self.tank, self.relief, self.makeup, self.leak].map(|(f, df)| f + df * dp)
    }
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
                stroke_m: cylinder.max_length_m - cylinder.min_length_m,
                cushion_m: cylinder.cushion_m,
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

    /// Where the actuator stands at joint angle `theta_rad`: a cylinder's stroke and dl/dθ
    /// (the linkage solved once for everything the actuator does at that angle).
    pub fn stroke(&self, theta_rad: f64) -> Result<Stroke, LinkageError> {
        match (&self.displacement, &self.actuator) {
            (Displacement::Cylinder { min_length_m, .. }, Actuator::Cylinder { linkage, .. }) => {
                let g = linkage.geometry(theta_rad)?;
                Ok(Stroke {
                    stroke_m: g.length_m - min_length_m,
                    ratio: g.dl_dtheta_m_per_rad,
                })
            }
            (
                Displacement::Motor {
                    displacement_m3_per_rad,
                },
                _,
            ) => Ok(Stroke {
                stroke_m: 0.0,
                ratio: *displacement_m3_per_rad,
            }),
            (Displacement::Cylinder { .. }, Actuator::SwingMotor { .. }) => Ok(Stroke {
                stroke_m: 0.0,
                ratio: 0.0,
            }),
        }
    }

    /// The loads on the joint (pressures, friction, cushions, stops) at a stroke and joint
    /// rate.
    pub fn output(&self, at: &Stroke, rate_rad_per_s: f64) -> ActuatorOutput {
        let s = &self.state;
        let d = &self.drive;
        let Stroke {
            stroke_m: stroke,
            ratio,
        } = *at;
        let mut out = ActuatorOutput {
            pressure_torque_nm: 0.0,
            friction_torque_nm: 0.0,
            stop_damping_torque_nm: 0.0,
            stop_spring_torque_nm: 0.0,
            stop_elastic_j: 0.0,
            at_stop: None,
            ratio,
        };
        match self.displacement {
            Displacement::Motor {
                displacement_m3_per_rad,
            } => {
                out.pressure_torque_nm =
                    (s.pressure_a_pa - s.pressure_b_pa) * displacement_m3_per_rad;
                out.friction_torque_nm = -(d.viscous_friction * rate_rad_per_s
                    + d.coulomb_friction * coulomb_sign(rate_rad_per_s));
            }
            Displacement::Cylinder {
                head_area_m2,
                rod_area_m2,
                stroke_m,
                cushion_m,
                ..
            } => {
                let v = ratio * rate_rad_per_s;
                let pressure_force = s.pressure_a_pa * head_area_m2 - s.pressure_b_pa * rod_area_m2;
                let friction_force =
                    -(d.viscous_friction * v + d.coulomb_friction * coulomb_sign(v));
                // Cushions: the closing chamber's throttle brakes the last `cushion_m`.
                let mut damping_force = 0.0;
                if stroke < cushion_m && v < 0.0 {
                    let depth = ((cushion_m - stroke) / cushion_m).min(1.0);
                    damping_force -= CUSHION_PA_S_PER_M * head_area_m2 * depth * v;
                } else if stroke > stroke_m - cushion_m && v > 0.0 {
                    let depth = ((stroke - (stroke_m - cushion_m)) / cushion_m).min(1.0);
                    damping_force -= CUSHION_PA_S_PER_M * rod_area_m2 * depth * v;
                }
                // Stops: unilateral spring-dampers past either end; the force pushes back
                // into the stroke and never pulls (leaving, the damper lets go).
                let (k, c) = (
                    STOP_STIFFNESS_PA_PER_M * head_area_m2,
                    STOP_DAMPING_PA_S_PER_M * head_area_m2,
                );
                let mut spring_force = 0.0;
                for (penetration, speed_in, outward, end) in [
                    (-stroke, -v, 1.0, StrokeEnd::Retracted),
                    (stroke - stroke_m, v, -1.0, StrokeEnd::Extended),
                ] {
                    if penetration > 0.0 {
                        let total = (k * penetration + c * speed_in).max(0.0);
                        spring_force += outward * k * penetration;
                        damping_force += outward * (total - k * penetration);
                        out.stop_elastic_j += 0.5 * k * penetration * penetration;
                        out.at_stop = Some(end);
                    }
                }
                out.pressure_torque_nm = pressure_force * ratio;
                out.friction_torque_nm = friction_force * ratio;
                out.stop_damping_torque_nm = damping_force * ratio;
                out.stop_spring_torque_nm = spring_force * ratio;
            }
        }
        out
    }

    /// How far the piston stands from stroke end `end`, m (negative past it; infinite for a
    /// motor).
    pub fn distance_to_end(&self, at: &Stroke, end: StrokeEnd) -> f64 {
        match (&self.displacement, end) {
            (Displacement::Cylinder { .. }, StrokeEnd::Retracted) => at.stroke_m,
            (Displacement::Cylinder { stroke_m, .. }, StrokeEnd::Extended) => {
                stroke_m - at.stroke_m
            }
            (Displacement::Motor { .. }, _) => f64::INFINITY,
        }
    }

    /// Joint rate per unit of spool opening moving towards `+θ` (`positive`) or `−θ` at
    /// stroke `at` and the present pressures, rad/s: the faster of the meter-in edge at the
    /// margin (`K·√Δp_LS/A_in`, a resistive load) and the meter-out edge with the outlet
    /// chamber's pressure (`K·√(p_out − p_t)/A_out`, a load that runs ahead of the oil),
    /// through `|dl/dθ|` (or the motor's displacement).
    pub fn rate_per_spool(&self, at: &Stroke, positive: bool) -> f64 {
        let k = self.valve_coefficient;
        let c = &self.circuit;
        let ratio = at.ratio;
        // Fed from A when the chamber A grows with the motion.
        let from_a = (ratio >= 0.0) == positive;
        let (p_out, area_in, area_out) = match self.displacement {
            Displacement::Motor {
                displacement_m3_per_rad,
            } => (
                if from_a {
                    self.state.pressure_b_pa
                } else {
                    self.state.pressure_a_pa
                },
                displacement_m3_per_rad,
                displacement_m3_per_rad,
            ),
            Displacement::Cylinder {
                head_area_m2,
                rod_area_m2,
                ..
            } => {
                if from_a {
                    (self.state.pressure_b_pa, head_area_m2, rod_area_m2)
                } else {
                    (self.state.pressure_a_pa, rod_area_m2, head_area_m2)
                }
            }
        };
        let meter_in = k * c.pump.margin_pa.sqrt() / area_in;
        let meter_out =
            self.drive.meter_out_ratio * k * orifice(p_out - c.tank_pressure_pa).0.max(0.0)
                / area_out;
        let arm = match self.displacement {
            Displacement::Motor { .. } => 1.0,
            Displacement::Cylinder { .. } => ratio.abs(),
        };
        meter_in.max(meter_out) / arm.max(1e-9)
    }

    /// The joint servo's spool command for a set-point moving at `setpoint_rate`:
    /// `u = dir·clamp(K·(q_d − q) + q̇_d/g + K_r·(q̇_d − q̇)/g − dir·K_p·(p_L − p̄_L), −1, 1)`
    /// with `g` the joint rate per unit spool ([`Self::rate_per_spool`]) in the way the
    /// set-point moves, dir the sign of dl/dθ (spool → +θ), p_L the load pressure and p̄_L
    /// its low-pass. The feed-forward opens the valve as far as the set-point's rate needs —
    /// never further — so the joint follows behind its set-point.
    pub fn servo(
        &self,
        setpoint_rad: f64,
        setpoint_rate_rad_per_s: f64,
        theta_rad: f64,
        rate_rad_per_s: f64,
        at: &Stroke,
        load_pressure_lowpass_pa: f64,
    ) -> f64 {
        let d = &self.drive;
        let direction = self.direction(at);
        let moving_up = if setpoint_rate_rad_per_s != 0.0 {
            setpoint_rate_rad_per_s > 0.0
        } else {
            setpoint_rad >= theta_rad
        };
        let gain = self.rate_per_spool(at, moving_up).max(1e-9);
        let damping = direction
            * d.servo_pressure_feedback_per_pa
            * (self.load_pressure_pa() - load_pressure_lowpass_pa);
        let command = d.servo_gain_per_rad * (setpoint_rad - theta_rad)
            + setpoint_rate_rad_per_s / gain
            + d.servo_rate_feedback * (setpoint_rate_rad_per_s - rate_rad_per_s) / gain
            - damping;
        direction * command.clamp(-1.0, 1.0)
    }

    /// The spool's opening at the end of a substep of `dt_s` commanded to `spool_command`:
    /// a first-order lag, `u += (u_cmd − u)·min(dt/τ, 1)`.
    fn spool_after(&self, spool_command: f64, dt_s: f64) -> f64 {
        let command = spool_command.clamp(-1.0, 1.0);
        self.state.spool
            + (command - self.state.spool) * (dt_s / self.drive.spool_time_constant_s).min(1.0)
    }

    /// What the actuator asks of the pump over a substep of `dt_s` commanded to
    /// `spool_command`: the meter-in flow at the margin through the opening the spool will
    /// have ([`Self::advance`] meters with it), `K·|u|·√Δp_LS`, and the pressure of the
    /// chamber it feeds — so that the shares the pump hands out are those the valves take.
    pub fn demand(&self, spool_command: f64, dt_s: f64) -> (f64, f64) {
        let u = self.spool_after(spool_command, dt_s);
        let load = if u >= 0.0 {
            self.state.pressure_a_pa
        } else {
            self.state.pressure_b_pa
        };
        (
            self.valve_coefficient * u.abs() * self.circuit.pump.margin_pa.sqrt(),
            load,
        )
    }

    /// The flows of a chamber at pressure `p` (the other at `other`): fed by the pump with
    /// opening `into`, drained to tank with opening `out`.
    fn chamber_flows(
        &self,
        p: f64,
        other: f64,
        into: f64,
        out: f64,
        supply: &Supply,
    ) -> ChamberFlows {
        let k = self.valve_coefficient;
        let c = &self.circuit;
        let leak = self.drive.leakage_m3_per_s_per_pa;
        let mut flows = ChamberFlows::default();
        if into > 0.0 {
            let compensated = supply.share * supply.margin_pa.sqrt();
            let (headroom, slope) = orifice(supply.max_pressure_pa - p);
            flows.pump = if headroom <= 0.0 {
                (0.0, 0.0)
            } else if headroom < compensated {
                (k * into * headroom, -k * into * slope)
            } else {
                (k * into * compensated, 0.0)
            };
        }
        if out > 0.0 {
            let (q, dq) = orifice(p - c.tank_pressure_pa);
            let k_out = k * self.drive.meter_out_ratio;
            flows.tank = (k_out * out * q, k_out * out * dq);
        }
        if p > c.relief_pressure_pa {
            flows.relief = (
                RELIEF_CONDUCTANCE * (p - c.relief_pressure_pa),
                RELIEF_CONDUCTANCE,
            );
        }
        if p < c.tank_pressure_pa {
            flows.makeup = (
                MAKEUP_CONDUCTANCE * (c.tank_pressure_pa - p),
                -MAKEUP_CONDUCTANCE,
            );
        }
        flows.leak = (leak * (p - other), leak);
        flows
    }

    /// Advances spool and chamber pressures by `dt_s` with the valve commanded to
    /// `spool_command` (−1 … 1) while the joint moves at `rate_rad_per_s` (the rate this
    /// substep ends with) at stroke `at`, fed by `supply`. Linearly implicit in each pressure
    /// (the orifice, relief, make-up and leakage terms), so the fast valve–chamber poles stay
    /// stable. Books the energies in `audit` at the substep's mean pressures and returns the
    /// flow drawn from the pump, m³/s.
    pub fn advance(
        &mut self,
        spool_command: f64,
        at: &Stroke,
        rate_rad_per_s: f64,
        supply: &Supply,
        dt_s: f64,
        audit: &mut EnergyAudit,
    ) -> f64 {
        let d = self.drive;
        let c = self.circuit;
        self.state.spool = self.spool_after(spool_command, dt_s);
        let u = self.state.spool;
        let (u_plus, u_minus) = (u.max(0.0), (-u).max(0.0));
        let Stroke {
            stroke_m: stroke,
            ratio,
        } = *at;
        let (volume_a, volume_b, swept_a, swept_b) = match self.displacement {
            Displacement::Motor { .. } => {
                let swept = ratio * rate_rad_per_s;
                (d.dead_volume_m3, d.dead_volume_m3, swept, -swept)
            }
            Displacement::Cylinder {
                head_area_m2,
                rod_area_m2,
                stroke_m,
                ..
            } => {
                let x = stroke.clamp(0.0, stroke_m);
                let rod_speed = ratio * rate_rad_per_s;
                (
                    d.dead_volume_m3 + head_area_m2 * x,
                    d.dead_volume_m3 + rod_area_m2 * (stroke_m - x),
                    head_area_m2 * rod_speed,
                    -rod_area_m2 * rod_speed,
                )
            }
        };
        let (pa, pb) = (self.state.pressure_a_pa, self.state.pressure_b_pa);
        let flows_a = self.chamber_flows(pa, pb, u_plus, u_minus, supply);
        let flows_b = self.chamber_flows(pb, pa, u_minus, u_plus, supply);
        let mut pump_flow = 0.0;
        for (p, flows, swept, volume, is_a) in [
            (pa, &flows_a, swept_a, volume_a, true),
            (pb, &flows_b, swept_b, volume_b, false),
        ] {
            let (net, slope) = flows.net();
            let gain = c.bulk_modulus_pa / volume * dt_s;
            // p_new = p + gain·(net − swept + slope·(p_new − p))
            let p_new = (p + gain * (net - swept) / (1.0 - gain * slope)).max(0.0);
            let dp = p_new - p;
            let [pump, tank, relief, makeup, leak] = flows.at(dp);
            let mean = 0.5 * (p + p_new);
            audit.pump_in_j += supply.pressure_pa * pump * dt_s;
            audit.metering_in_loss_j += (supply.pressure_pa - mean) * pump * dt_s;
            audit.metering_out_loss_j += mean * tank * dt_s;
            audit.relief_loss_j += mean * relief * dt_s;
            audit.tank_in_j += c.tank_pressure_pa * makeup * dt_s;
            audit.leakage_loss_j +=
                (c.tank_pressure_pa - mean) * makeup * dt_s + mean * leak * dt_s;
            audit.oil_j += mean * (pump - tank - relief + makeup - leak - swept) * dt_s;
            pump_flow += pump;
            if is_a {
                self.state.pressure_a_pa = p_new;
            } else {
                self.state.pressure_b_pa = p_new;
            }
        }
        pump_flow
    }

    /// The valve opening that moves the joint in `+θ`: `+1` if the spool extending the
    /// cylinder (or turning the motor forward) increases θ.
    pub fn direction(&self, at: &Stroke) -> f64 {
        if at.ratio < 0.0 { -1.0 } else { 1.0 }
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
