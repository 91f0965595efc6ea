//! hydrotwin: the command-line tools, over the server's layers.
//!
//! The layers are crates of their own under `server/`, lowest first (ARCHITECTURE.md): cargo
//! refuses an import circle between them. This crate re-exports each under its old module
//! name, so `hydrotwin::session`, `hydrotwin::serve` and the rest name one thing each.
//!
//! Only these crates know file and wire formats: they read machine descriptions (TOML) and
//! speak JSON, converting to and from the core's SI types.

pub mod cli;
pub mod fuzzing;

pub use hydrotwin_hardware as hardware;
pub use hydrotwin_record::{self as record, topics};
pub use hydrotwin_render as render;
pub use hydrotwin_scene as scene;
pub use hydrotwin_serve::{self as serve, catalog, launch, stream};
pub use hydrotwin_session as session;
pub use hydrotwin_sim::{failure, identify, input, machines, scenario};

#[cfg(test)]
mod layering {
    //! The crate's top-level modules import one another without a circle: each may use only
    //! modules below it (`crate::<module>` outside comments, read from the sources).

    use std::collections::{BTreeMap, BTreeSet};
    use std::path::Path;

    /// The modules of `modules` named as `crate::<module>` in `path` (a file, or every file
    /// under a directory).
    fn uses(path: &Path, modules: &BTreeSet<String>, found: &mut BTreeSet<String>) {
        if path.is_dir() {
            for entry in std::fs::read_dir(path).into_iter().flatten().flatten() {
                uses(&entry.path(), modules, found);
            }
            return;
        }
        if path.extension().is_none_or(|e| e != "rs") {
            return;
        }
        let text = std::fs::read_to_string(path).unwrap_or_default();
        for line in text.lines() {
            let code = line.split("//").next().unwrap_or_default();
            for (i, _) in code.match_indices("crate::") {
                let name: String = code[i + "crate::".len()..]
                    .chars()
                    .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
                    .collect();
                if modules.contains(&name) {
                    found.insert(name);
                }
            }
        }
    }

    /// A circle through `m` on the current `path`, depth first.
    fn circle(
        m: &str,
        edges: &BTreeMap<String, BTreeSet<String>>,
        path: &mut Vec<String>,
        done: &mut BTreeSet<String>,
    ) -> Option<Vec<String>> {
        if let Some(at) = path.iter().position(|p| p == m) {
            let mut circle = path[at..].to_vec();
            circle.push(m.to_owned());
            return Some(circle);
        }
        if !done.insert(m.to_owned()) {
            return None;
        }
        path.push(m.to_owned());
        for next in edges.get(m).into_iter().flatten() {
            if let Some(found) = circle(next, edges, path, done) {
                return Some(found);
            }
        }
        path.pop();
        None
    }

    /// `src`'s top-level modules and the modules each names, as `crate::<module>`.
    fn edges(src: &Path) -> BTreeMap<String, BTreeSet<String>> {
        let modules: BTreeSet<String> = std::fs::read_dir(src)
            .into_iter()
            .flatten()
            .flatten()
            .map(|e| {
                let name = e.file_name().to_string_lossy().into_owned();
                name.strip_suffix(".rs").map_or(name.clone(), str::to_owned)
            })
            .filter(|name| !matches!(name.as_str(), "lib" | "main"))
            .collect();
        modules
            .iter()
            .map(|m| {
                let mut found = BTreeSet::new();
                uses(&src.join(format!("{m}.rs")), &modules, &mut found);
                uses(&src.join(m), &modules, &mut found);
                found.remove(m);
                (m.clone(), found)
            })
            .collect()
    }

    /// Cargo refuses a circle between the layers' crates; inside each crate, its top-level
    /// modules import one another without one either.
    #[test]
    fn the_modules_import_one_another_without_a_circle() {
        let server = Path::new(env!("CARGO_MANIFEST_DIR"));
        let layers = [
            "session", "hardware", "record", "scene", "render", "sim", "serve",
        ];
        let mut all = BTreeMap::new();
        for crate_dir in layers
            .iter()
            .map(|l| server.join(l))
            .chain([server.to_owned()])
        {
            let edges = edges(&crate_dir.join("src"));
            assert!(!edges.is_empty(), "{}: no modules", crate_dir.display());
            let mut done = BTreeSet::new();
            for m in edges.keys() {
                let found = circle(m, &edges, &mut Vec::new(), &mut done);
                assert!(
                    found.is_none(),
                    "an import circle in {}: {found:?}",
                    crate_dir.display()
                );
            }
            all.insert(crate_dir, edges);
        }
        let modules: usize = all.values().map(BTreeMap::len).sum();
        assert!(modules > 30, "{all:?}");
        let sim = &all[&server.join("sim")];
        assert!(sim["scenario"].contains("identify"), "{sim:?}");
    }
}
