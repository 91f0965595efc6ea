//! Identified parameter sets as files (`identify --out`) and the free-motion model a session
//! or scenario is told to use (`LoadModelChoice`).

use crate::failure::Failure;
use control_core::dynamics::FreeMotion;
use control_core::machine::Machine;
use serde_json::Value;
use std::path::{Path, PathBuf};

/// The format tag of [`IdentifiedSet`] files.
pub const IDENTIFIED_SET_FORMAT: &str = "hydrotwin-identified-set/1";

/// An identified parameter set as `identify --out` writes it (JSON): which machine and
/// model, each parameter's name, value and standard deviation. A session or scenario loads
/// it as its free-motion model (`load_model = "FILE.json"`).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IdentifiedSet {
    /// [`IDENTIFIED_SET_FORMAT`].
    pub format: String,
    /// The machine's ID.
    pub machine: String,
    /// `static` or `dynamic`.
    pub model: String,
    /// Each parameter's name, in the model's layout.
    pub names: Vec<String>,
    /// Its value.
    pub values: Vec<f64>,
    /// Its standard deviation.
    pub std: Vec<f64>,
}

impl IdentifiedSet {
    /// The set in an `identify` report.
    pub fn from_report(report: &Value) -> Option<Self> {
        let parameters = report.get("parameters")?.as_array()?;
        let pick = |key: &str| -> Option<Vec<f64>> {
            parameters.iter().map(|p| p.get(key)?.as_f64()).collect()
        };
        Some(Self {
            format: IDENTIFIED_SET_FORMAT.to_owned(),
            machine: report.get("machine")?.as_str()?.to_owned(),
            model: report.get("model")?.as_str()?.to_owned(),
            names: parameters
                .iter()
                .map(|p| Some(p.get("name")?.as_str()?.to_owned()))
                .collect::<Option<_>>()?,
            values: pick("estimate")?,
            std: pick("std")?,
        })
    }

    /// Writes it to `path`.
    pub fn write(&self, path: &Path) -> Result<(), Failure> {
        let text = serde_json::to_string_pretty(self)
            .map_err(|e| Failure::input("io", format!("{}: {e}", path.display())))?;
        std::fs::write(path, text + "\n")
            .map_err(|e| Failure::input("io", format!("{}: {e}", path.display())))
    }

    /// Reads one from `path` and checks its shape: the format, a known model, as many names,
    /// values and deviations, all finite.
    pub fn read(path: &Path) -> Result<Self, String> {
        let name = path.display();
        let text = std::fs::read_to_string(path).map_err(|e| format!("{name}: {e}"))?;
        let set: Self = serde_json::from_str(&text).map_err(|e| format!("{name}: {e}"))?;
        if set.format != IDENTIFIED_SET_FORMAT {
            return Err(format!(
                "{name}: format {:?}, expected {IDENTIFIED_SET_FORMAT:?}",
                set.format
            ));
        }
        FreeMotion::parse(&set.model).map_err(|why| format!("{name}: model {why}"))?;
        if set.values.len() != set.names.len() || set.std.len() != set.names.len() {
            return Err(format!(
                "{name}: {} names, {} values, {} deviations",
                set.names.len(),
                set.values.len(),
                set.std.len()
            ));
        }
        if let Some(i) = set.values.iter().position(|v| !v.is_finite()) {
            return Err(format!("{name}: {} is not finite", set.names[i]));
        }
        Ok(set)
    }

    /// Its kind of model.
    pub fn kind(&self) -> FreeMotion {
        FreeMotion::from_name(&self.model).unwrap_or_default()
    }
}

/// Where a session's or scenario's free-motion model comes from.
#[derive(Clone, Debug, PartialEq)]
pub enum LoadModelChoice {
    /// The machine file's parameters.
    Described(FreeMotion),
    /// An identified set, read from `path`.
    Identified {
        /// The file.
        path: PathBuf,
        /// What it holds.
        set: std::sync::Arc<IdentifiedSet>,
    },
}

impl Default for LoadModelChoice {
    fn default() -> Self {
        Self::Described(FreeMotion::default())
    }
}

impl LoadModelChoice {
    /// `static`, `dynamic` or the path of an identified set (a name ending in `.json`).
    pub fn parse(name: &str) -> Result<Self, String> {
        if name.ends_with(".json") {
            let path = PathBuf::from(name);
            let set = IdentifiedSet::read(&path)?;
            Ok(Self::Identified {
                path,
                set: std::sync::Arc::new(set),
            })
        } else {
            FreeMotion::parse(name)
                .map(Self::Described)
                .map_err(|why| format!("{why}, or an identified set FILE.json"))
        }
    }

    /// The kind of model.
    pub fn kind(&self) -> FreeMotion {
        match self {
            Self::Described(kind) => *kind,
            Self::Identified { set, .. } => set.kind(),
        }
    }

    /// How it is named in results: the kind, or the kind and the file.
    pub fn describe(&self) -> String {
        match self {
            Self::Described(kind) => kind.name().to_owned(),
            Self::Identified { path, set } => format!("{} ({})", set.model, path.display()),
        }
    }

    /// The identified parameters, checked against `machine`; `None` for the described model.
    pub fn parameters(&self, machine: &Machine) -> Result<Option<&[f64]>, String> {
        match self {
            Self::Described(_) => Ok(None),
            Self::Identified { path, set } if set.machine != machine.id => Err(format!(
                "{}: identified on {}, not {}",
                path.display(),
                set.machine,
                machine.id
            )),
            Self::Identified { set, .. } => Ok(Some(&set.values)),
        }
    }
}
