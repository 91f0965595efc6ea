//! The energy audit of a run: every joule that enters the machine (the pumps, the tank line
//! through the anti-cavitation valves, the grab cylinders, the environment's work on the
//! tool, a load picked up), where it is stored (the arm's and base's kinetic and potential
//! energy, the compressed oil, the stops' and tracks' springs) and where it is lost
//! (metering edges and compensators, reliefs, leakage, friction, cushions and stops, the
//! tracks' damping). The balance `in − Δstored − losses` is what the integration
//! leaves unexplained.

/// Energies of a run so far, J: the inputs and losses cumulative from the start, the stored
/// ones as they are now.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct EnergyAudit {
    /// Hydraulic energy the pumps delivered, `∫p_p·Q_p dt`.
    pub pump_in_j: f64,
    /// Energy the anti-cavitation valves took from the tank line, `∫p_t·Q dt`.
    pub tank_in_j: f64,
    /// Work of the grab arms on the head, `∫f_grab·v_tool dt` (the machine's own cylinders).
    pub grab_in_j: f64,
    /// Work of the environment on the tool, `∫f_env·v_tool dt` (negative: the tool works on it).
    pub environment_in_j: f64,
    /// Energy of loads picked up (a cut tree: its potential and kinetic energy as it joins
    /// the head) less that of loads released.
    pub payload_in_j: f64,
    /// Throttling across the meter-in edges and their compensators, `∫(p_p − p)·Q dt`.
    pub metering_in_loss_j: f64,
    /// Throttling across the meter-out edges into the tank line, `∫p·Q dt`.
    pub metering_out_loss_j: f64,
    /// Port reliefs, `∫p·Q dt`.
    pub relief_loss_j: f64,
    /// Cross-port leakage and the anti-cavitation valves' own drop.
    pub leakage_loss_j: f64,
    /// Rod, seal and motor friction.
    pub friction_loss_j: f64,
    /// End-of-stroke cushions and the stops' damping.
    pub stop_loss_j: f64,
    /// The tracks' damping on the ground, and the motion a fall ends in it.
    pub support_loss_j: f64,
    /// Kinetic energy of arm, upper structure, undercarriage and payload, `½·vᵀM v`.
    pub kinetic_j: f64,
    /// Potential energy in gravity, `Σ m·g·z` (world frame).
    pub potential_j: f64,
    /// Compression energy of the oil in every chamber, `∫p·V/β dp`.
    pub oil_j: f64,
    /// Elastic energy of the cylinders' stops.
    pub stop_elastic_j: f64,
    /// Elastic energy of the tracks on the ground.
    pub support_elastic_j: f64,
}

impl EnergyAudit {
    /// Everything that came in.
    pub fn inputs_j(&self) -> f64 {
        self.pump_in_j + self.tank_in_j + self.grab_in_j + self.environment_in_j + self.payload_in_j
    }

    /// Everything stored now.
    pub fn stored_j(&self) -> f64 {
        self.kinetic_j
            + self.potential_j
            + self.oil_j
            + self.stop_elastic_j
            + self.support_elastic_j
    }

    /// Everything lost.
    pub fn losses_j(&self) -> f64 {
        self.metering_in_loss_j
            + self.metering_out_loss_j
            + self.relief_loss_j
            + self.leakage_loss_j
            + self.friction_loss_j
            + self.stop_loss_j
            + self.support_loss_j
    }

    /// What the books leave unexplained since `start`: `inputs − (stored − stored₀) − losses`.
    pub fn residual_j(&self, start: &EnergyAudit) -> f64 {
        (self.inputs_j() - start.inputs_j())
            - (self.stored_j() - start.stored_j())
            - (self.losses_j() - start.losses_j())
    }

    /// The scale the residual is judged against: the larger side of the books since `start`,
    /// the inputs (each in absolute value) or the losses with every store's change (each in
    /// absolute value).
    pub fn scale_j(&self, start: &EnergyAudit) -> f64 {
        let d = |a: f64, b: f64| (a - b).abs();
        let inputs = d(self.pump_in_j, start.pump_in_j)
            + d(self.tank_in_j, start.tank_in_j)
            + d(self.grab_in_j, start.grab_in_j)
            + d(self.environment_in_j, start.environment_in_j)
            + d(self.payload_in_j, start.payload_in_j);
        let outputs = (self.losses_j() - start.losses_j())
            + d(self.kinetic_j, start.kinetic_j)
            + d(self.potential_j, start.potential_j)
            + d(self.oil_j, start.oil_j)
            + d(self.stop_elastic_j, start.stop_elastic_j)
            + d(self.support_elastic_j, start.support_elastic_j);
        inputs.max(outputs)
    }
}
