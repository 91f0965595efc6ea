//! Reading recorded samples: a CSV file (columns by name) or an MCAP recording of
//! `hydrotwin sim run` (the measured values of `/machine/joints` and `/machine/pressures`,
//! the base's tilt from `/machine/tip`).

use crate::failure::Failure;
use hydrotwin_record as record;
use hydrotwin_record::topics::{self, Topic};
use std::path::Path;

/// Recorded samples: one entry per sample, `line` naming it in messages (a CSV line, an MCAP
/// message number).
#[derive(Debug, Clone, Default)]
pub struct Samples {
    /// Where each sample came from.
    pub line: Vec<usize>,
    /// Time, s (increasing).
    pub t_s: Vec<f64>,
    /// Joint angles, rad.
    pub q_rad: Vec<Vec<f64>>,
    /// `[head, rod]` pressures per joint, Pa.
    pub pressures_pa: Vec<Vec<[f64; 2]>>,
    /// The base's `[roll, pitch, heave]` (rad, rad, m; as [`control_core::sim::BaseTilt`])
    /// per sample, where the recording has it (an inclinometer on the upper structure, the
    /// simulator's base); without it the base counts as level and fixed.
    pub base: Option<Vec<[f64; 3]>>,
}

/// Reads a CSV recording; columns `base_roll,base_pitch,base_heave` (rad, rad, m), when all
/// three are there, give the base's tilt.
pub fn read_csv(path: &Path, dof: usize) -> Result<Samples, Failure> {
    let name = path.display();
    let text = std::fs::read_to_string(path)
        .map_err(|e| Failure::input("input", format!("{name}: {e}")))?;
    let mut lines = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty());
    let Some((_, header)) = lines.next() else {
        return Err(Failure::input(
            "input",
            format!("{name}: empty file; the first line must be a header"),
        ));
    };
    let columns: Vec<&str> = header.split(',').map(str::trim).collect();
    let mut wanted = vec!["t".to_owned()];
    wanted.extend((1..=dof).map(|j| format!("q{j}")));
    for j in 1..=dof {
        wanted.extend([format!("p_head{j}"), format!("p_rod{j}")]);
    }
    let mut index = Vec::with_capacity(wanted.len());
    for w in &wanted {
        let Some(i) = columns.iter().position(|c| c == w) else {
            return Err(Failure::input(
                "input",
                format!(
                    "{name}: line 1: the header has no column {w:?} (needs {})",
                    wanted.join(",")
                ),
            ));
        };
        index.push(i);
    }
    let base_columns: Option<Vec<usize>> = ["base_roll", "base_pitch", "base_heave"]
        .iter()
        .map(|w| columns.iter().position(|c| c == w))
        .collect();
    if let Some(found) = &base_columns {
        wanted.extend(["base_roll", "base_pitch", "base_heave"].map(str::to_owned));
        index.extend(found);
    }
    let mut recording = Samples {
        base: base_columns.as_ref().map(|_| Vec::new()),
        ..Samples::default()
    };
    for (n, line) in lines {
        let fields: Vec<&str> = line.split(',').map(str::trim).collect();
        let mut values = Vec::with_capacity(index.len());
        for (w, &i) in wanted.iter().zip(&index) {
            let field = fields.get(i).ok_or_else(|| {
                Failure::input(
                    "input",
                    format!(
                        "{name}: line {}: {} fields, no value for {w:?}",
                        n + 1,
                        fields.len()
                    ),
                )
            })?;
            let value: f64 = field.parse().map_err(|_| {
                Failure::input(
                    "input",
                    format!("{name}: line {}: {w} = {field:?} is not a number", n + 1),
                )
            })?;
            if !value.is_finite() {
                return Err(Failure::input(
                    "input",
                    format!("{name}: line {}: {w} = {field} is not finite", n + 1),
                ));
            }
            values.push(value);
        }
        if let Some(previous) = recording.t_s.last()
            && values[0] <= *previous
        {
            return Err(Failure::input(
                "input",
                format!(
                    "{name}: line {}: t = {} does not increase (previous {previous})",
                    n + 1,
                    values[0]
                ),
            ));
        }
        recording.line.push(n + 1);
        recording.t_s.push(values[0]);
        recording.q_rad.push(values[1..=dof].to_vec());
        recording.pressures_pa.push(
            (0..dof)
                .map(|j| [values[1 + dof + 2 * j], values[2 + dof + 2 * j]])
                .collect(),
        );
        if let Some(base) = recording.base.as_mut() {
            let at = 1 + 3 * dof;
            base.push([values[at], values[at + 1], values[at + 2]]);
        }
    }
    if recording.t_s.is_empty() {
        return Err(Failure::input(
            "input",
            format!("{name}: no data lines after the header"),
        ));
    }
    Ok(recording)
}

/// Reads an MCAP recording of `hydrotwin sim run`: the measured values of `/machine/joints`
/// and `/machine/pressures` at the same log times, and the base's tilt from `/machine/tip`
/// where it has it (a file cut short reads up to its last whole chunk).
pub fn read_mcap(path: &Path, dof: usize) -> Result<Samples, Failure> {
    let name = path.display();
    let recording = record::read(path).map_err(|e| Failure::input("input", e.to_string()))?;
    let mut pressures = std::collections::BTreeMap::new();
    for (n, m) in recording.topic(Topic::Pressures).enumerate() {
        match m.decode::<topics::Pressures>() {
            Ok(p) if p.measured_pa.len() == dof => {
                let pairs: Vec<[f64; 2]> = p.measured_pa.iter().map(|p| p.map(|r| r.0)).collect();
                pressures.insert(m.log_time_ns, pairs);
            }
            _ => {
                return Err(Failure::input(
                    "input",
                    format!(
                        "{name}: /machine/pressures message {}: no {dof} measured [head, rod] pairs",
                        n + 1
                    ),
                ));
            }
        }
    }
    let bases: std::collections::BTreeMap<u64, [f64; 3]> = recording
        .topic(Topic::Tip)
        .filter_map(|m| {
            let base = m.decode::<topics::Tip>().ok()?.base?;
            Some((m.log_time_ns, [base.roll_rad, base.pitch_rad, base.heave_m]))
        })
        .collect();
    let mut samples = Samples {
        base: (!bases.is_empty()).then(Vec::new),
        ..Samples::default()
    };
    for (n, m) in recording.topic(Topic::Joints).enumerate() {
        let q = m
            .decode::<topics::Joints>()
            .ok()
            .map(|j| topics::values(&j.measured_rad))
            .filter(|q| q.len() == dof)
            .ok_or_else(|| {
                Failure::input(
                    "input",
                    format!(
                        "{name}: /machine/joints message {}: no {dof} measured angles",
                        n + 1
                    ),
                )
            })?;
        let Some(p) = pressures.get(&m.log_time_ns) else {
            continue;
        };
        let t = m.log_time_ns as f64 * 1e-9;
        if samples.t_s.last().is_some_and(|last| t <= *last)
            || q.iter().chain(p.iter().flatten()).any(|v| !v.is_finite())
        {
            continue; // a repeated time or a faulted reading: not a usable sample
        }
        let base = match samples.base {
            Some(_) => match bases.get(&m.log_time_ns) {
                Some(b) if b.iter().all(|v| v.is_finite()) => Some(*b),
                _ => continue, // no tilt at this time
            },
            None => None,
        };
        samples.line.push(n + 1);
        samples.t_s.push(t);
        samples.q_rad.push(q);
        samples.pressures_pa.push(p.clone());
        if let (Some(all), Some(b)) = (samples.base.as_mut(), base) {
            all.push(b);
        }
    }
    if samples.t_s.is_empty() {
        return Err(Failure::input(
            "input",
            format!("{name}: no /machine/joints with matching /machine/pressures messages"),
        ));
    }
    Ok(samples)
}
