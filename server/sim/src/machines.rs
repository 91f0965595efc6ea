//! Machine descriptions: the built-in files under `assets/machines/` (embedded in the
//! binary) or any TOML file, parsed, checked and converted to SI once.

use crate::input::{FileError, Named, builtin_or_file, parse_toml};
use control_core::description::MachineFile;
use control_core::machine::Machine;
use std::sync::OnceLock;

/// The machines shipped with hydrotwin: `(id, file name, TOML text)`.
pub const BUILTIN: [(&str, &str, &str); 2] = [
    (
        "excavator-cat215",
        "assets/machines/excavator-cat215.toml",
        include_str!("../../../assets/machines/excavator-cat215.toml"),
    ),
    (
        "feller-buncher-cat325",
        "assets/machines/feller-buncher-cat325.toml",
        include_str!("../../../assets/machines/feller-buncher-cat325.toml"),
    ),
];

/// Why a machine description could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum MachineLoadError {
    /// Neither a built-in ID nor a readable file.
    #[error(
        "unknown machine {spec:?}: not a built-in ID ({known}) and not a readable file: {reason}"
    )]
    Unknown {
        /// What was asked for.
        spec: String,
        /// The built-in IDs.
        known: String,
        /// Why the file could not be read.
        reason: String,
    },
    /// The file was read but a field is wrong.
    #[error(transparent)]
    Invalid(#[from] FileError),
}

/// Loads a built-in machine by ID (parsed and checked on first use, then kept: its text is
/// part of the binary), or a TOML file by path (read and checked on every call).
pub fn load(spec: &str) -> Result<Machine, MachineLoadError> {
    static PARSED: [OnceLock<Machine>; BUILTIN.len()] = [const { OnceLock::new() }; BUILTIN.len()];
    let named = builtin_or_file(spec, &BUILTIN.map(|(id, _, _)| id)).map_err(|u| {
        MachineLoadError::Unknown {
            spec: spec.to_owned(),
            known: u.known,
            reason: u.reason,
        }
    })?;
    match named {
        Named::Builtin(index) => {
            if let Some(machine) = PARSED[index].get() {
                return Ok(machine.clone());
            }
            let (_, file, text) = BUILTIN[index];
            let machine = parse(file, text)?;
            Ok(PARSED[index].get_or_init(|| machine).clone())
        }
        Named::File(text) => parse(spec, &text),
    }
}

/// The text of the machine file `spec` names (a built-in ID's embedded file, or the file
/// at a path), as [`load`] reads it.
pub fn source(spec: &str) -> Result<String, MachineLoadError> {
    match builtin_or_file(spec, &BUILTIN.map(|(id, _, _)| id)) {
        Ok(Named::Builtin(index)) => Ok(BUILTIN[index].2.to_owned()),
        Ok(Named::File(text)) => Ok(text),
        Err(u) => Err(MachineLoadError::Unknown {
            spec: spec.to_owned(),
            known: u.known,
            reason: u.reason,
        }),
    }
}

/// Parses, checks and converts one machine file; `file` names it in errors.
pub fn parse(file: &str, text: &str) -> Result<Machine, MachineLoadError> {
    let machine_file: MachineFile = parse_toml(file, text)?;
    let table: toml::Table = text.parse().map_err(|e: toml::de::Error| {
        FileError::new(file, text, e.span(), "(document)", e.message().trim())
    })?;
    check_assumed(&toml::Value::Table(table), "")
        .map_err(|(field, reason)| FileError::new(file, text, None, field, reason))?;
    Ok(machine_file
        .into_machine()
        .map_err(|e| FileError::new(file, text, None, e.field, e.reason))?)
}

/// Every `assumed = [...]` entry must name a field of the table it sits in (dotted paths
/// into inline tables allowed), so provenance cannot silently point at nothing.
fn check_assumed(value: &toml::Value, path: &str) -> Result<(), (String, String)> {
    match value {
        toml::Value::Table(table) => {
            if let Some(assumed) = table.get("assumed") {
                let Some(entries) = assumed.as_array() else {
                    return Err((
                        join(path, "assumed"),
                        "must be a list of field names".into(),
                    ));
                };
                for (i, entry) in entries.iter().enumerate() {
                    let field = join(path, &format!("assumed[{i}]"));
                    let Some(name) = entry.as_str() else {
                        return Err((field, "must be a field name (a string)".into()));
                    };
                    let mut here = Some(value);
                    for part in name.split('.') {
                        here = here.and_then(|v| v.as_table()).and_then(|t| t.get(part));
                    }
                    if here.is_none() || name == "assumed" || name == "source" {
                        return Err((field, format!("{name:?} is not a field of this section")));
                    }
                }
            }
            for (key, child) in table {
                check_assumed(child, &join(path, key))?;
            }
            Ok(())
        }
        toml::Value::Array(items) => {
            for (i, item) in items.iter().enumerate() {
                check_assumed(item, &format!("{path}[{i}]"))?;
            }
            Ok(())
        }
        _ => Ok(()),
    }
}

fn join(path: &str, key: &str) -> String {
    if path.is_empty() {
        key.to_owned()
    } else {
        format!("{path}.{key}")
    }
}
