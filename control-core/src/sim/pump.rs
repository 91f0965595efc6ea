//! The load-sensing pump and the flow sharing of post-compensated valves (the circuit of
//! Axin 2015, ch. 2, and of Komatsu's CLSS or Rexroth's LUDV blocks).
//!
//! Each working function asks for `D_i = K_i·|u_i|·√Δp_LS` (its meter-in edge at the
//! load-sensing margin, held there by its compensator). The pump follows the highest load:
//! `p_p = clamp(max p_L,i + Δp_LS, p_standby, p_max)`; it can deliver
//! `Q_avail = min(Q_max, P_max/p_p)` (displacement at rated speed; the engine's power through
//! the torque limiter). Short of flow, the post-compensators let the common drop across every
//! meter-in edge fall together, so each function gets the same share
//! `s = min(1, Q_avail/ΣD_i)` of its demand and every function slows alike.

use crate::machine::Pump;

/// What the pump offers the valves during one substep.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Supply {
    /// Pump pressure, Pa.
    pub pressure_pa: f64,
    /// Share of its demand each function gets, 0–1.
    pub share: f64,
    /// Load-sensing margin, Pa.
    pub margin_pa: f64,
    /// Pressure cut-off: no meter-in edge passes oil into a chamber above it, Pa.
    pub max_pressure_pa: f64,
}

/// What limits the pump now.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum PumpLimit {
    /// It delivers what the valves ask.
    #[default]
    None,
    /// Its displacement at rated speed.
    Flow,
    /// The engine's power.
    Power,
    /// The pressure cut-off (a function stalled against a load or a stop).
    Pressure,
}

/// The pump's working point, for traces and recordings.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PumpState {
    /// Pump pressure, Pa.
    pub pressure_pa: f64,
    /// Flow delivered to the valves, m³/s.
    pub flow_m3_per_s: f64,
    /// Flow the spools ask for at the margin, m³/s.
    pub demand_m3_per_s: f64,
    /// Flow it could deliver at this pressure, m³/s.
    pub available_m3_per_s: f64,
    /// Share of its demand each function gets.
    pub share: f64,
    /// What limits it.
    pub limit: PumpLimit,
}

impl PumpState {
    /// Hydraulic power delivered, `p_p·Q`, W.
    pub fn power_w(&self) -> f64 {
        self.pressure_pa * self.flow_m3_per_s
    }
}

/// The pump's answer to the functions' demands `(D_i, p_L,i)` (m³/s at the margin, and the
/// pressure of the chamber each one feeds, Pa). The flow actually delivered is set by the
/// valves afterwards ([`PumpState::flow_m3_per_s`] is 0 here).
pub fn supply(pump: &Pump, demands: impl Iterator<Item = (f64, f64)>) -> (Supply, PumpState) {
    let (mut total, mut highest) = (0.0, f64::NEG_INFINITY);
    for (demand, load) in demands {
        if demand > 0.0 {
            total += demand;
            highest = f64::max(highest, load);
        }
    }
    let wanted = if total > 0.0 {
        highest + pump.margin_pa
    } else {
        pump.standby_pressure_pa
    };
    let pressure = wanted.clamp(pump.standby_pressure_pa, pump.max_pressure_pa);
    let by_power = pump.max_power_w / pressure;
    let available = pump.max_flow_m3_per_s.min(by_power);
    let share = if total > available {
        available / total
    } else {
        1.0
    };
    let limit = if wanted > pump.max_pressure_pa {
        PumpLimit::Pressure
    } else if share < 1.0 && by_power < pump.max_flow_m3_per_s {
        PumpLimit::Power
    } else if share < 1.0 {
        PumpLimit::Flow
    } else {
        PumpLimit::None
    };
    (
        Supply {
            pressure_pa: pressure,
            share,
            margin_pa: pump.margin_pa,
            max_pressure_pa: pump.max_pressure_pa,
        },
        PumpState {
            pressure_pa: pressure,
            flow_m3_per_s: 0.0,
            demand_m3_per_s: total,
            available_m3_per_s: available,
            share,
            limit,
        },
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    const PUMP: Pump = Pump {
        max_flow_m3_per_s: 400.0 / 60_000.0,
        max_power_w: 93.5e3,
        standby_pressure_pa: 2.5e6,
        margin_pa: 2e6,
        max_pressure_pa: 34.3e6,
    };

    #[test]
    fn the_pump_follows_the_highest_load_and_shares_a_short_flow_alike() {
        let (idle, _) = supply(&PUMP, [(0.0, 20e6)].into_iter());
        assert_eq!(idle.pressure_pa, 2.5e6);
        assert_eq!(idle.share, 1.0);
        let (s, state) = supply(&PUMP, [(1e-3, 8e6), (2e-3, 12e6)].into_iter());
        assert_eq!(s.pressure_pa, 14e6);
        assert_eq!(s.share, 1.0);
        assert_eq!(state.limit, PumpLimit::None);
        // 600 L/min asked at 14 MPa: the 400 L/min displacement limits (power allows 401).
        let (s, state) = supply(&PUMP, [(5e-3, 8e6), (5e-3, 12e6)].into_iter());
        assert!((s.share - PUMP.max_flow_m3_per_s / 10e-3).abs() < 1e-12);
        assert_eq!(state.limit, PumpLimit::Flow);
        // At 30 MPa the engine's 93.5 kW give 187 L/min.
        let (s, state) = supply(&PUMP, [(5e-3, 28e6)].into_iter());
        assert!((s.share * 5e-3 * 30e6 - 93.5e3).abs() < 1e-6);
        assert_eq!(state.limit, PumpLimit::Power);
        let (s, state) = supply(&PUMP, [(1e-4, 34e6)].into_iter());
        assert_eq!(s.pressure_pa, PUMP.max_pressure_pa);
        assert_eq!(state.limit, PumpLimit::Pressure);
    }
}
