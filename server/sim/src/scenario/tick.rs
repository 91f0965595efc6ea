//! One tick of a scenario run as a typed record, and the one place it becomes the trace's
//! columns: [`TickRecord::columns`] walks every signal with its name and value, so the
//! trace's header ([`TickRecord::column_names`]) and its rows ([`TickRecord::flatten`])
//! cannot disagree.

use super::metrics::{ENERGY_SIGNALS, EnergyBooks, MACHINE_SIGNALS, MachineSignals};
use control_core::machine::JOYSTICK_AXES;

/// The names the columns are labelled with: the operator coordinates (`coordinate:`,
/// `force:`, `true_force:`) and the controller's target coordinates (`target:`).
pub struct Labels<'a> {
    /// Operator coordinates, e.g. `r`, `theta`, `z`, `bucket_angle`.
    pub coordinates: &'a [&'a str],
    /// Target coordinates (the feller-buncher's approach 2 has its own).
    pub targets: &'a [&'a str],
}

/// What a run keeps of one tick (SI units; coordinates in the operator's task space, C0 for
/// points and forces).
#[derive(Clone, Debug)]
pub struct TickRecord<const N: usize> {
    /// The tick's end, s.
    pub t_s: f64,
    /// The tool's operator coordinates from the true joints.
    pub coordinates: [f64; N],
    /// The controller's target.
    pub target: [f64; N],
    /// True joint angles, rad.
    pub joints_rad: [f64; N],
    /// Measured joint angles, rad.
    pub joints_measured_rad: [f64; N],
    /// True `[head, rod]` pressures, Pa.
    pub pressures_pa: [[f64; 2]; N],
    /// Measured ones, Pa.
    pub pressures_measured_pa: [[f64; 2]; N],
    /// The contact force estimate, operator coordinates.
    pub force: [f64; N],
    /// The true contact force in the same coordinates.
    pub true_force: [f64; N],
    /// The joystick handle's pose, m and rad.
    pub joystick_pose: [f64; 6],
    /// Each axis's law stiffness.
    pub stiffness: [f64; 6],
    /// Each axis's law offset.
    pub offset: [f64; 6],
    /// Tip-over margin, m.
    pub tip_margin_m: f64,
    /// The tool point in C0, m.
    pub tool_m: [f64; 3],
    /// Force of the environment on the tool in C0, N.
    pub contact_n: [f64; 3],
    /// Joint set-points, rad.
    pub setpoints_rad: [f64; N],
    /// The oscillation monitor reports the force loop oscillating.
    pub oscillating: bool,
    /// True joint rates, rad/s.
    pub rates_rad_per_s: [f64; N],
    /// Valve spools, −1 … 1.
    pub spools: [f64; N],
    /// Each cylinder at a stop: −1 retracted, 1 extended, 0 free.
    pub at_stop: [f64; N],
    /// The whole machine's signals ([`MACHINE_SIGNALS`]).
    pub machine: MachineSignals,
    /// The energy audit's books ([`ENERGY_SIGNALS`]).
    pub books: EnergyBooks,
}

impl<const N: usize> TickRecord<N> {
    /// A record with every value NaN (or zero): the column names' record, and the start of
    /// one filled from elsewhere.
    pub fn blank() -> Self {
        let nan = [f64::NAN; N];
        Self {
            t_s: f64::NAN,
            coordinates: nan,
            target: nan,
            joints_rad: nan,
            joints_measured_rad: nan,
            pressures_pa: [[f64::NAN; 2]; N],
            pressures_measured_pa: [[f64::NAN; 2]; N],
            force: nan,
            true_force: nan,
            joystick_pose: [f64::NAN; 6],
            stiffness: [f64::NAN; 6],
            offset: [f64::NAN; 6],
            tip_margin_m: f64::NAN,
            tool_m: [f64::NAN; 3],
            contact_n: [f64::NAN; 3],
            setpoints_rad: nan,
            oscillating: false,
            rates_rad_per_s: nan,
            spools: nan,
            at_stop: nan,
            machine: MachineSignals::default(),
            books: EnergyBooks::default(),
        }
    }

    /// Every trace column of this tick, in order: `column(name, value)`, the name made only
    /// when the caller asks for it.
    pub fn columns(&self, labels: &Labels<'_>, mut column: impl FnMut(&dyn Fn() -> String, f64)) {
        let per_joint =
            |column: &mut dyn FnMut(&dyn Fn() -> String, f64), prefix: &str, values: &[f64; N]| {
                for (j, v) in values.iter().enumerate() {
                    column(&|| format!("{prefix}:{j}"), *v);
                }
            };
        let labelled = |column: &mut dyn FnMut(&dyn Fn() -> String, f64),
                        prefix: &str,
                        names: &[&str],
                        values: &[f64]| {
            for (name, v) in names.iter().zip(values) {
                column(&|| format!("{prefix}:{name}"), *v);
            }
        };
        let pressures = |column: &mut dyn FnMut(&dyn Fn() -> String, f64),
                         prefix: &str,
                         values: &[[f64; 2]; N]| {
            for (j, [head, rod]) in values.iter().enumerate() {
                column(&|| format!("{prefix}:{j}:head"), *head);
                column(&|| format!("{prefix}:{j}:rod"), *rod);
            }
        };
        let c = &mut column;
        c(&|| "t".into(), self.t_s);
        labelled(c, "coordinate", labels.coordinates, &self.coordinates);
        labelled(c, "target", labels.targets, &self.target);
        per_joint(c, "joint", &self.joints_rad);
        per_joint(c, "measured_joint", &self.joints_measured_rad);
        pressures(c, "pressure", &self.pressures_pa);
        pressures(c, "measured_pressure", &self.pressures_measured_pa);
        labelled(c, "force", labels.coordinates, &self.force);
        labelled(c, "true_force", labels.coordinates, &self.true_force);
        labelled(c, "joystick", &JOYSTICK_AXES, &self.joystick_pose);
        labelled(c, "stiffness", &JOYSTICK_AXES, &self.stiffness);
        labelled(c, "offset", &JOYSTICK_AXES, &self.offset);
        c(&|| "tip_margin".into(), self.tip_margin_m);
        labelled(c, "tool", &["x", "y", "z"], &self.tool_m);
        labelled(c, "contact", &["x", "y", "z"], &self.contact_n);
        per_joint(c, "setpoint", &self.setpoints_rad);
        c(
            &|| "oscillating".into(),
            if self.oscillating { 1.0 } else { 0.0 },
        );
        per_joint(c, "rate", &self.rates_rad_per_s);
        per_joint(c, "spool", &self.spools);
        per_joint(c, "at_stop", &self.at_stop);
        for (name, read) in &MACHINE_SIGNALS {
            c(&|| (*name).to_owned(), read(&self.machine));
        }
        for (name, read) in &ENERGY_SIGNALS {
            c(&|| format!("energy:{name}"), read(&self.books));
        }
    }

    /// The trace's column names for runs labelled `labels`.
    pub fn column_names(labels: &Labels<'_>) -> Vec<String> {
        let mut names = Vec::new();
        Self::blank().columns(labels, |name, _| names.push(name()));
        names
    }

    /// This tick's row: its values in column order, into `row` (cleared first).
    pub fn flatten(&self, labels: &Labels<'_>, row: &mut Vec<f64>) {
        row.clear();
        self.columns(labels, |_, value| row.push(value));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_header_and_the_row_agree() {
        let labels = Labels {
            coordinates: &["r", "theta", "z", "bucket_angle"],
            targets: &["r", "theta", "z", "bucket_angle"],
        };
        let names = TickRecord::<4>::column_names(&labels);
        let mut record = TickRecord::<4>::blank();
        record.joints_rad[2] = 0.25;
        record.pressures_measured_pa[1][1] = 7e6;
        record.oscillating = true;
        let mut row = Vec::new();
        record.flatten(&labels, &mut row);
        assert_eq!(names.len(), row.len());
        let at = |name: &str| names.iter().position(|n| n == name).map(|i| row[i]);
        assert_eq!(at("joint:2"), Some(0.25));
        assert_eq!(at("measured_pressure:1:rod"), Some(7e6));
        assert_eq!(at("oscillating"), Some(1.0));
        assert_eq!(names[0], "t");
        assert!(names.iter().any(|n| n == "energy:residual"));
        assert!(names.iter().any(|n| n == "stiffness:rz"));
    }
}
