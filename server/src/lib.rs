//! hydrotwin: the server and command-line tools around `control-core`.
//!
//! Only this crate knows file and wire formats: it reads machine descriptions (TOML) and
//! speaks JSON, converting to and from the core's SI types.

pub mod catalog;
pub mod cli;
pub mod failure;
pub mod fuzzing;
pub mod hardware;
pub mod identify;
pub mod input;
pub mod launch;
pub mod machines;
pub mod record;
pub mod render;
pub mod scenario;
pub mod scene;
pub mod serve;
pub mod session;
pub mod stream;
pub mod topics;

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

    #[test]
    fn the_modules_import_one_another_without_a_circle() {
        let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
        let modules: BTreeSet<String> = std::fs::read_dir(&src)
            .into_iter()
            .flatten()
            .flatten()
            .map(|e| {
                let name = e.file_name().to_string_lossy().into_owned();
                name.strip_suffix(".rs").map_or(name.clone(), str::to_owned)
            })
            .filter(|name| !matches!(name.as_str(), "lib" | "main"))
            .collect();
        assert!(modules.len() > 10, "{modules:?}");
        let edges: BTreeMap<String, BTreeSet<String>> = modules
            .iter()
            .map(|m| {
                let mut found = BTreeSet::new();
                uses(&src.join(format!("{m}.rs")), &modules, &mut found);
                uses(&src.join(m), &modules, &mut found);
                found.remove(m);
                (m.clone(), found)
            })
            .collect();
        assert!(edges["serve"].contains("session"), "{edges:?}");
        let mut done = BTreeSet::new();
        for m in &modules {
            let found = circle(m, &edges, &mut Vec::new(), &mut done);
            assert!(found.is_none(), "an import circle: {found:?}");
        }
    }
}
