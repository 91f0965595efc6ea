//! The trace of a run and the metrics computed from it.
//!
//! Signals (columns of the trace, one row per control tick): `coordinate:<c>` (the tool's
//! operator coordinates from the true joints), `target:<c>`, `joint:<i>` (true, rad),
//! `measured_joint:<i>`, `pressure:<i>:head|rod` (true, Pa), `measured_pressure:<i>:…`,
//! `force:<c>` (the estimate), `true_force:<c>` (the true contact in the same coordinates),
//! `joystick:<axis>`, `stiffness:<axis>`, `offset:<axis>`, `tip_margin` (m), `tool:x|y|z`
//! (C0, m), `contact:x|y|z` (force of the environment on the tool, C0, N), `setpoint:<i>`,
//! `oscillating` (1 while the controller's oscillation monitor reports the force loop
//! oscillating, else 0), `rate:<i>` (true joint rate, rad/s), `spool:<i>` (−1…1),
//! `at_stop:<i>` (−1 retracted, 1 extended, 0 free), the [`MACHINE_SIGNALS`] (`pump:pressure`
//! Pa, `pump:flow` / `pump:demand` m³/s, `pump:share`, `pump:power` W, `base:roll` /
//! `base:pitch` rad, `base:heave` m, `track_lift` m, `payload` kg) and the energy audit's
//! [`ENERGY_SIGNALS`] (`energy:<book>`, J; `energy:residual` is what the books leave
//! unexplained since the start, `energy:scale` the larger side of them).

use super::ScenarioError;
use super::file::{MetricFile, MetricKind, Quantity};
use crate::identify::{IdentifyOptions, Samples};
use control_core::machine::Machine;
use serde_json::{Value, json};

/// A trace column: its name and how it is read from `T`.
pub type Signal<T> = (&'static str, fn(&T) -> f64);

/// The simulator's whole-machine signals: the pump's working point, the base's tilt and the
/// tracks' lift, the payload; each with how it is read.
pub const MACHINE_SIGNALS: [Signal<MachineSignals>; 10] = [
    ("pump:pressure", |m| m.pump.pressure_pa),
    ("pump:flow", |m| m.pump.flow_m3_per_s),
    ("pump:demand", |m| m.pump.demand_m3_per_s),
    ("pump:share", |m| m.pump.share),
    ("pump:power", |m| m.pump.power_w()),
    ("base:roll", |m| m.tilt.roll_rad),
    ("base:pitch", |m| m.tilt.pitch_rad),
    ("base:heave", |m| m.tilt.heave_m),
    ("track_lift", |m| m.tilt.track_lift_m),
    ("payload", |m| m.payload_kg),
];

/// What [`MACHINE_SIGNALS`] read.
#[derive(Clone, Copy, Debug, Default)]
pub struct MachineSignals {
    /// The pump.
    pub pump: control_core::sim::PumpState,
    /// The base, as the joints and pressures were measured (at the tick's start).
    pub tilt: control_core::sim::BaseTilt,
    /// Mass at the tool, kg.
    pub payload_kg: f64,
}

/// The energy audit's books (`energy:<name>`, J) with how each is read; `residual` is what
/// they leave unexplained since the start and `environment_held` what the environment holds.
pub const ENERGY_SIGNALS: [Signal<EnergyBooks>; 21] = [
    ("pump_in", |e| e.now.pump_in_j),
    ("tank_in", |e| e.now.tank_in_j),
    ("grab_in", |e| e.now.grab_in_j),
    ("environment_in", |e| e.now.environment_in_j),
    ("payload_in", |e| e.now.payload_in_j),
    ("metering_in_loss", |e| e.now.metering_in_loss_j),
    ("metering_out_loss", |e| e.now.metering_out_loss_j),
    ("relief_loss", |e| e.now.relief_loss_j),
    ("leakage_loss", |e| e.now.leakage_loss_j),
    ("friction_loss", |e| e.now.friction_loss_j),
    ("stop_loss", |e| e.now.stop_loss_j),
    ("support_loss", |e| e.now.support_loss_j),
    ("kinetic", |e| e.now.kinetic_j),
    ("potential", |e| e.now.potential_j),
    ("oil", |e| e.now.oil_j),
    ("stop_elastic", |e| e.now.stop_elastic_j),
    ("support_elastic", |e| e.now.support_elastic_j),
    ("environment_held", |e| e.environment_held_j),
    ("inputs", |e| e.now.inputs_j() - e.start.inputs_j()),
    ("scale", |e| e.now.scale_j(&e.start)),
    ("residual", |e| e.now.residual_j(&e.start)),
];

/// What [`ENERGY_SIGNALS`] read: the books now and at the start, and the environment's.
#[derive(Clone, Copy, Debug, Default)]
pub struct EnergyBooks {
    /// Now.
    pub now: control_core::sim::EnergyAudit,
    /// At the start of the run.
    pub start: control_core::sim::EnergyAudit,
    /// Energy the environment holds now, J.
    pub environment_held_j: f64,
}

/// One row per tick, in a fixed column layout.
#[derive(Clone)]
pub struct Trace {
    names: Vec<String>,
    data: Vec<f64>,
}

impl std::fmt::Debug for Trace {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Trace")
            .field("signals", &self.width())
            .field(
                "rows",
                &self.data.len().checked_div(self.width()).unwrap_or(0),
            )
            .finish()
    }
}

impl Trace {
    /// A trace of these columns ([`super::tick::TickRecord::column_names`]).
    pub fn new(names: Vec<String>) -> Self {
        Self {
            names,
            data: Vec::with_capacity(1 << 20),
        }
    }

    /// The columns' names, in order.
    pub fn names(&self) -> &[String] {
        &self.names
    }

    /// Columns per row.
    pub fn width(&self) -> usize {
        self.names.len()
    }

    /// Room for `rows` more rows, so a run of known length never moves its trace.
    pub fn reserve_rows(&mut self, rows: usize) {
        self.data.reserve(rows.saturating_mul(self.width()));
    }

    /// Appends a row (ignored unless it has one value per signal); rows come in time order.
    pub fn push(&mut self, row: &[f64]) {
        if row.len() == self.width() {
            self.data.extend_from_slice(row);
        }
    }

    /// The column of a signal.
    pub fn column(&self, name: &str) -> Option<usize> {
        self.names.iter().position(|n| n == name)
    }

    /// Writes the trace to `path`: [`Self::write_npy`] when its name ends in `.npy`, else
    /// [`Self::write_csv`].
    pub fn write(&self, path: &std::path::Path) -> std::io::Result<()> {
        let out = std::io::BufWriter::with_capacity(1 << 20, std::fs::File::create(path)?);
        if path
            .extension()
            .is_some_and(|e| e.eq_ignore_ascii_case("npy"))
        {
            self.write_npy(out)
        } else {
            self.write_csv(out)
        }
    }

    /// Writes the trace as CSV, a header of signal names and one line per tick (each value
    /// as Rust prints an `f64`: the shortest decimal that reads back the same).
    pub fn write_csv(&self, mut out: impl std::io::Write) -> std::io::Result<()> {
        writeln!(out, "{}", self.names.join(","))?;
        for row in self.rows() {
            for (i, value) in row.iter().enumerate() {
                if i > 0 {
                    out.write_all(b",")?;
                }
                write!(out, "{value}")?;
            }
            out.write_all(b"\n")?;
        }
        out.flush()
    }

    /// Writes the trace as a NumPy `.npy` file (format 1.0, or 2.0 for a header over 64 KiB):
    /// a structured array with one little-endian float64 field per signal, named as the
    /// CSV's header, one record per tick — `numpy.load(path)["tool:x"]`, or
    /// `pandas.DataFrame(numpy.load(path))`. The values are the trace's own, bit for bit.
    pub fn write_npy(&self, mut out: impl std::io::Write) -> std::io::Result<()> {
        let fields: String = self
            .names
            .iter()
            .map(|n| {
                format!(
                    "('{}', '<f8'), ",
                    n.replace('\\', "\\\\").replace('\'', "\\'")
                )
            })
            .collect();
        let rows = self.data.len().checked_div(self.width()).unwrap_or(0);
        let mut header =
            format!("{{'descr': [{fields}], 'fortran_order': False, 'shape': ({rows},), }}");
        // The magic, the version, the header's length, then the header padded with spaces
        // and ended by a newline so that the data start on a 64-byte boundary.
        let long = header.len() + 11 > usize::from(u16::MAX);
        let prefix = if long { 12 } else { 10 };
        let padded = (prefix + header.len() + 1).div_ceil(64) * 64;
        header.extend(std::iter::repeat_n(' ', padded - prefix - header.len() - 1));
        header.push('\n');
        out.write_all(b"\x93NUMPY")?;
        if long {
            out.write_all(&[2, 0])?;
            let len = u32::try_from(header.len())
                .map_err(|_| std::io::Error::other("the trace has too many signals for .npy"))?;
            out.write_all(&len.to_le_bytes())?;
        } else {
            out.write_all(&[1, 0])?;
            out.write_all(&(header.len() as u16).to_le_bytes())?;
        }
        out.write_all(header.as_bytes())?;
        let mut bytes = Vec::with_capacity(8 * 4096);
        for values in self.data.chunks(4096) {
            bytes.clear();
            bytes.extend(values.iter().flat_map(|v| v.to_le_bytes()));
            out.write_all(&bytes)?;
        }
        out.flush()
    }

    fn rows(&self) -> impl Iterator<Item = &[f64]> {
        self.data.chunks_exact(self.width())
    }

    /// Times and rows within `[from_s, to_s]`.
    pub fn window(&self, from_s: f64, to_s: Option<f64>) -> (Vec<f64>, Vec<&[f64]>) {
        let rows: Vec<&[f64]> = self.rows_within(from_s, to_s).collect();
        (rows.iter().map(|r| r[0]).collect(), rows)
    }

    /// The rows within `[from_s, to_s]` (the rows' times rise, so the window is one run of
    /// them).
    fn rows_within(&self, from_s: f64, to_s: Option<f64>) -> impl Iterator<Item = &[f64]> {
        let to = to_s.unwrap_or(f64::INFINITY);
        self.rows()
            .skip_while(move |r| r[0] < from_s - 1e-9)
            .take_while(move |r| r[0] <= to + 1e-9)
    }

    /// A signal's times and values within `[from_s, to_s]`, or why there are none (no such
    /// signal, or no sample in the window).
    pub fn signal(
        &self,
        name: &str,
        from_s: f64,
        to_s: Option<f64>,
    ) -> Result<(Vec<f64>, Vec<f64>), String> {
        let c = self
            .column(name)
            .ok_or_else(|| format!("no signal {name:?} on this machine"))?;
        let (t, x): (Vec<f64>, Vec<f64>) =
            self.rows_within(from_s, to_s).map(|r| (r[0], r[c])).unzip();
        if t.is_empty() {
            return Err("the window holds no samples".into());
        }
        Ok((t, x))
    }
}

/// A metric's value and verdict.
#[derive(Clone, Debug, PartialEq)]
pub struct MetricResult {
    /// Its name.
    pub name: String,
    /// Its kind.
    pub kind: MetricKind,
    /// The value.
    pub value: f64,
    /// Lower bound, if any.
    pub min: Option<f64>,
    /// Upper bound, if any.
    pub max: Option<f64>,
    /// Within the bounds (and finite).
    pub passed: bool,
}

impl MetricResult {
    fn new(m: &MetricFile, value: f64) -> Self {
        let passed = value.is_finite()
            && m.min.is_none_or(|lo| value >= lo)
            && m.max.is_none_or(|hi| value <= hi);
        Self {
            name: m.name.clone(),
            kind: m.kind,
            value,
            min: m.min,
            max: m.max,
            passed,
        }
    }

    /// `m` without a value (its window was not reached): not passed.
    pub(super) fn unmeasured(m: &MetricFile) -> Self {
        Self::new(m, f64::NAN)
    }

    /// `{"value", "min", "max", "passed"}`.
    pub fn to_json(&self) -> Value {
        json!({
            "kind": self.kind,
            "value": if self.value.is_finite() { json!(self.value) } else { Value::Null },
            "min": self.min,
            "max": self.max,
            "passed": self.passed,
        })
    }
}

/// Checks a metric entry.
pub(super) fn check(m: &MetricFile) -> Result<(), String> {
    if m.min.is_none() && m.max.is_none() {
        return Err(format!("metric {:?} needs a bound (min or max)", m.name));
    }
    if !matches!(
        m.kind,
        MetricKind::Identification | MetricKind::Events | MetricKind::EnergyBalance
    ) && m.signal.is_empty()
    {
        return Err(format!("metric {:?} needs a signal", m.name));
    }
    if m.kind == MetricKind::RmsError && m.profile.is_empty() {
        return Err(format!("metric {:?}: rms_error needs a profile", m.name));
    }
    if m.kind == MetricKind::SettlingTime && !m.tolerance.is_some_and(|t| t.is_finite() && t > 0.0)
    {
        return Err(format!(
            "metric {:?}: settling_time needs a positive tolerance",
            m.name
        ));
    }
    if m.kind == MetricKind::Identification && m.quantity.is_none() {
        return Err(format!(
            "metric {:?}: an identification metric needs its quantity",
            m.name
        ));
    }
    if m.kind == MetricKind::Identification
        && m.quantity.is_some_and(Quantity::per_parameter)
        && !m.signal.split_once(':').is_some_and(|(model, name)| {
            matches!(model, "static" | "dynamic" | "base") && !name.is_empty()
        })
    {
        return Err(format!(
            "metric {:?}: {} needs the parameter as its signal, `static:<name>`, `dynamic:<name>` or `base:<leading parameter>` (e.g. static:P1, base:link4.Ixy)",
            m.name,
            m.quantity.map_or("", Quantity::name)
        ));
    }
    if m.to_s
        .is_some_and(|to| to.partial_cmp(&m.from_s) != Some(std::cmp::Ordering::Greater))
    {
        return Err(format!("metric {:?}: to_s must come after from_s", m.name));
    }
    Ok(())
}

/// Evaluates a trace metric. `Err` when its signal or window does not exist.
pub(super) fn evaluate(
    m: &MetricFile,
    trace: &Trace,
    events: &[EventRecord],
    end_s: f64,
) -> Result<MetricResult, String> {
    let (from, to) = (m.from_s, m.to_s);
    let value = match m.kind {
        MetricKind::Events => {
            let until = to.unwrap_or(end_s);
            events
                .iter()
                .filter(|e| e.kind == m.signal && e.t_s >= from && e.t_s <= until)
                .count() as f64
        }
        MetricKind::Deviation => deviation(&tool_path(m, trace)?),
        MetricKind::Travel if m.signal == "tool" => {
            let path = tool_path(m, trace)?;
            match (path.first(), path.last()) {
                (Some(a), Some(b)) => distance(a, b),
                _ => f64::NAN,
            }
        }
        // How far `coordinate:<c>` ran ahead of `target:<c>` in the way the run travels
        // (start to end), m: positive only while the tool leads the operator's target.
        MetricKind::Lead => {
            let (_, c) = trace.signal(&format!("coordinate:{}", m.signal), from, to)?;
            let (_, target) = trace.signal(&format!("target:{}", m.signal), from, to)?;
            let (_, whole) = trace.signal(&format!("coordinate:{}", m.signal), 0.0, None)?;
            let way = (whole.last().unwrap_or(&0.0) - whole.first().unwrap_or(&0.0)).signum();
            c.iter()
                .zip(&target)
                .map(|(c, t)| (c - t) * way)
                .fold(f64::NEG_INFINITY, f64::max)
        }
        // The largest retreat of `coordinate:<c>` from the furthest point it reached in the
        // way the run travels, m (a tool that runs back along the line).
        MetricKind::RunBack => {
            let (_, whole) = trace.signal(&format!("coordinate:{}", m.signal), 0.0, None)?;
            let way = (whole.last().unwrap_or(&0.0) - whole.first().unwrap_or(&0.0)).signum();
            let (_, c) = trace.signal(&format!("coordinate:{}", m.signal), from, to)?;
            let mut furthest = f64::NEG_INFINITY;
            c.iter().fold(0.0, |back: f64, c| {
                furthest = furthest.max(c * way);
                back.max(furthest - c * way)
            })
        }
        // What the energy books leave unexplained at the end of the window, as a share of
        // the energy that went through them (`energy:residual / energy:scale`).
        MetricKind::EnergyBalance => {
            let (_, residual) = trace.signal("energy:residual", from, to)?;
            let (_, scale) = trace.signal("energy:scale", from, to)?;
            match (residual.last(), scale.last()) {
                (Some(r), Some(s)) if *s > 0.0 => (r / s).abs(),
                _ => 0.0,
            }
        }
        MetricKind::EstimateErrorRms => {
            let (_, estimate) = trace.signal(&format!("force:{}", m.signal), from, to)?;
            let (_, truth) = trace.signal(&format!("true_force:{}", m.signal), from, to)?;
            rms(estimate.iter().zip(&truth).map(|(e, t)| e - t))
        }
        // The share of the window's ticks in which the tool touches something along the
        // coordinate (`true_force:<c>` not 0): how long a tracked contact was kept.
        MetricKind::ContactShare => {
            let (_, truth) = trace.signal(&format!("true_force:{}", m.signal), from, to)?;
            let touching = truth.iter().filter(|f| **f != 0.0).count();
            touching as f64 / truth.len().max(1) as f64
        }
        // Over the window's ticks in contact: `rms(estimate − truth) / rms(truth)`, the
        // estimate's error as a share of the force it estimates (0 without contact).
        MetricKind::ContactEstimateError => {
            let (_, estimate) = trace.signal(&format!("force:{}", m.signal), from, to)?;
            let (_, truth) = trace.signal(&format!("true_force:{}", m.signal), from, to)?;
            let touching = || estimate.iter().zip(&truth).filter(|(_, t)| **t != 0.0);
            let truth_rms = rms(touching().map(|(_, t)| *t));
            if truth_rms > 0.0 {
                rms(touching().map(|(e, t)| e - t)) / truth_rms
            } else {
                0.0
            }
        }
        kind => {
            let (t, v) = trace.signal(&m.signal, from, to)?;
            match kind {
                MetricKind::Travel => {
                    v.last().unwrap_or(&f64::NAN) - v.first().unwrap_or(&f64::NAN)
                }
                MetricKind::Mean => v.iter().sum::<f64>() / v.len() as f64,
                MetricKind::Minimum => v.iter().copied().fold(f64::INFINITY, f64::min),
                MetricKind::Maximum => v.iter().copied().fold(f64::NEG_INFINITY, f64::max),
                MetricKind::MaxAbs => v.iter().map(|x| x.abs()).fold(0.0, f64::max),
                MetricKind::PeakToPeak => {
                    v.iter().copied().fold(f64::NEG_INFINITY, f64::max)
                        - v.iter().copied().fold(f64::INFINITY, f64::min)
                }
                MetricKind::Rms => rms(v.iter().copied()),
                MetricKind::RmsError => rms(t
                    .iter()
                    .zip(&v)
                    .map(|(t, v)| v - profile_at(&m.profile, *t))),
                MetricKind::Reversals => reversals(&v, m.tolerance.unwrap_or(0.0)) as f64,
                MetricKind::SettlingTime => settling_time(&t, &v, m.tolerance.unwrap_or(0.0)),
                other => return Err(format!("kind {other:?} is not a trace metric")),
            }
        }
    };
    Ok(MetricResult::new(m, value))
}

/// An identification metric from the identification results `{"static": …, "dynamic": …}`.
pub(super) fn identification(m: &MetricFile, results: &Value) -> Result<MetricResult, String> {
    let pick = |model: &str, pointer: &str| -> Result<Vec<f64>, String> {
        results
            .get(model)
            .and_then(|r| r.pointer(pointer))
            .and_then(Value::as_array)
            .map(|a| a.iter().map(|v| v.as_f64().unwrap_or(f64::NAN)).collect())
            .ok_or_else(|| format!("the {model} identification has no {pointer}"))
    };
    let quantity = m
        .quantity
        .ok_or_else(|| format!("metric {:?} has no quantity", m.name))?;
    let value = match quantity {
        q if q.per_parameter() => {
            let q = q.name();
            let (model, name) = m.signal.split_once(':').unwrap_or_default();
            let (report, list, key) = match model {
                "base" => ("dynamic", "base_parameters", "leading"),
                _ => (model, "parameters", "name"),
            };
            let parameter = results
                .get(report)
                .and_then(|r| r.get(list))
                .and_then(Value::as_array)
                .and_then(|a| {
                    a.iter()
                        .find(|p| p.get(key).and_then(Value::as_str) == Some(name))
                })
                .ok_or_else(|| format!("the {model} identification has no parameter {name:?}"))?;
            parameter
                .get(q)
                .and_then(Value::as_f64)
                .map(f64::abs)
                .ok_or_else(|| {
                    format!("the {model} identification gives no {q} for {name:?} (the machine file does not say its value, or it is 0)")
                })?
        }
        Quantity::StaticFreeTorqueRmsNm => norm(&pick("static", "/torque_error_rms_nm")?),
        _ => norm(&pick("dynamic", "/torque_error_rms_nm")?),
    };
    Ok(MetricResult::new(m, value))
}

fn norm(v: &[f64]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}

fn rms(values: impl Iterator<Item = f64>) -> f64 {
    let (sum, n) = values.fold((0.0, 0usize), |(s, n), v| (s + v * v, n + 1));
    if n == 0 {
        f64::NAN
    } else {
        (sum / n as f64).sqrt()
    }
}

/// The tool's path `[x, y, z]` (m, base frame) over the metric's window.
pub(super) fn tool_path(m: &MetricFile, trace: &Trace) -> Result<Vec<[f64; 3]>, String> {
    let (_, x) = trace.signal("tool:x", m.from_s, m.to_s)?;
    let (_, y) = trace.signal("tool:y", m.from_s, m.to_s)?;
    let (_, z) = trace.signal("tool:z", m.from_s, m.to_s)?;
    Ok(x.iter()
        .zip(&y)
        .zip(&z)
        .map(|((x, y), z)| [*x, *y, *z])
        .collect())
}

fn distance(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// Largest distance of the path from the straight line through its first and last points, m
/// (NaN for no path).
fn deviation(path: &[[f64; 3]]) -> f64 {
    if path.is_empty() {
        return f64::NAN;
    }
    distances_from_line(path).fold(0.0, f64::max)
}

/// Each point's distance from the straight line through the path's first and last points
/// (from the first point where they meet), m: `|v × d| / |d|`, `v` the point from the
/// first, `d` the last from the first.
pub(super) fn distances_from_line(path: &[[f64; 3]]) -> impl Iterator<Item = f64> + '_ {
    let (a, b) = match (path.first(), path.last()) {
        (Some(a), Some(b)) => (*a, *b),
        _ => ([0.0; 3], [0.0; 3]),
    };
    let d = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
    let length = distance(&a, &b);
    path.iter().map(move |p| {
        if length < 1e-9 {
            return distance(p, &a);
        }
        let v = [p[0] - a[0], p[1] - a[1], p[2] - a[2]];
        let cross = [
            v[1] * d[2] - v[2] * d[1],
            v[2] * d[0] - v[0] * d[2],
            v[0] * d[1] - v[1] * d[0],
        ];
        (cross[0].powi(2) + cross[1].powi(2) + cross[2].powi(2)).sqrt() / length
    })
}

/// Direction reversals: turns of the signal by more than `tolerance` from its last extreme.
fn reversals(v: &[f64], tolerance: f64) -> usize {
    let Some(&first) = v.first() else {
        return 0;
    };
    let (mut extreme, mut direction, mut count) = (first, 0i8, 0usize);
    for &x in v {
        match direction {
            0 if (x - extreme).abs() > tolerance => {
                direction = if x > extreme { 1 } else { -1 };
                extreme = x;
            }
            1 if x > extreme => extreme = x,
            1 if extreme - x > tolerance => {
                count += 1;
                direction = -1;
                extreme = x;
            }
            -1 if x < extreme => extreme = x,
            -1 if x - extreme > tolerance => {
                count += 1;
                direction = 1;
                extreme = x;
            }
            _ => {}
        }
    }
    count
}

/// Time from the window start until the signal stays within `tolerance` of its final value.
fn settling_time(t: &[f64], v: &[f64], tolerance: f64) -> f64 {
    let (Some(&start), Some(&last)) = (t.first(), v.last()) else {
        return f64::NAN;
    };
    let outside = v.iter().rposition(|x| (x - last).abs() > tolerance);
    match outside {
        None => 0.0,
        Some(i) => t.get(i + 1).map_or(f64::INFINITY, |ti| ti - start),
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::float_cmp, reason = "exact small cases")]
    use super::*;

    #[test]
    fn the_deviation_of_a_bent_path_is_its_offset() {
        let path = [[0.0, 0.0, 0.0], [1.0, 0.3, 0.0], [2.0, 0.0, 0.0]];
        assert!((deviation(&path) - 0.3).abs() < 1e-12);
    }

    #[test]
    fn reversals_need_the_tolerance() {
        let v = [0.0, 1.0, 0.0, 1.0, 0.95, 1.0, 0.0];
        assert_eq!(reversals(&v, 0.5), 3);
        assert_eq!(reversals(&v, 0.01), 5);
    }

    #[test]
    fn settling_is_the_last_exit_from_the_band() {
        let t = [0.0, 1.0, 2.0, 3.0, 4.0];
        let v = [0.0, 2.0, 0.8, 1.05, 1.0];
        assert_eq!(settling_time(&t, &v, 0.1), 3.0);
    }
}

/// Something that happened during a run.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct EventRecord {
    /// Simulated time, s.
    pub t_s: f64,
    /// What: `tip_over` (a track lifted more than 20 mm), `tip_over_cleared`, `end_stop` (a
    /// cylinder came to press on its stop), `grabbed`, `cut`, `bunched`, `action`,
    /// `fault_start`, `fault_end`, `estimate_lost`, `estimate_restored`, `uncertified`.
    pub kind: String,
    /// Details.
    pub detail: String,
}

/// Linear interpolation in `[[t, value], …]`, held at the ends.
pub fn profile_at(profile: &[[f64; 2]], t: f64) -> f64 {
    let Some(first) = profile.first() else {
        return 0.0;
    };
    if t <= first[0] {
        return first[1];
    }
    for w in profile.windows(2) {
        if t < w[1][0] {
            let s = (t - w[0][0]) / (w[1][0] - w[0][0]);
            return w[0][1] + s * (w[1][1] - w[0][1]);
        }
    }
    profile.last().map_or(0.0, |p| p[1])
}

/// Identifies the static and dynamic load models from the measured joints and pressures of
/// the metric's window, the way `hydrotwin identify` does from a recording.
pub(super) fn identify(
    machine: &Machine,
    trace: &Trace,
    metric: &MetricFile,
    rate_hz: f64,
) -> Result<Value, ScenarioError> {
    let dof = machine.dof();
    // At 100 Hz, as a recording holds it (and `hydrotwin identify` reads it back).
    let every = ((rate_hz / 100.0).round() as usize).max(1);
    let (t_s, rows) = trace.window(metric.from_s, metric.to_s);
    let (t_s, rows): (Vec<f64>, Vec<&[f64]>) = t_s.into_iter().zip(rows).step_by(every).unzip();
    let q_rad = rows
        .iter()
        .map(|r| {
            (0..dof)
                .map(|j| r[trace.column(&format!("measured_joint:{j}")).unwrap_or(0)])
                .collect()
        })
        .collect();
    let pressures_pa = rows
        .iter()
        .map(|r| {
            (0..dof)
                .map(|j| {
                    let head = trace
                        .column(&format!("measured_pressure:{j}:head"))
                        .unwrap_or(0);
                    let rod = trace
                        .column(&format!("measured_pressure:{j}:rod"))
                        .unwrap_or(0);
                    [r[head], r[rod]]
                })
                .collect()
        })
        .collect();
    let base = ["base:roll", "base:pitch", "base:heave"].map(|c| trace.column(c).unwrap_or(0));
    let samples = Samples {
        line: (1..=t_s.len()).collect(),
        base: Some(rows.iter().map(|r| base.map(|c| r[c])).collect()),
        t_s,
        q_rad,
        pressures_pa,
    };
    // One fit gives both models.
    let options = IdentifyOptions::default();
    let reports = crate::identify::identify_all(machine, &samples, &options)
        .map_err(|f| ScenarioError::Simulation(format!("identification: {}", f.message)))?;
    let mut out = serde_json::Map::new();
    out.insert("static".into(), reports.statics);
    out.insert("dynamic".into(), reports.dynamic.unwrap_or(Value::Null));
    Ok(Value::Object(out))
}
