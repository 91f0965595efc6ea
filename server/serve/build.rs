//! Embeds the browser console: every file under `web/src/` (served under `/app/`) and the
//! third-party files `web/vendor.txt` lists from `web/node_modules/` (served under
//! `/vendor/`). A listed file that is missing (`npm ci` not run) is left out with a warning;
//! the console then says so in the browser.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

fn files_under(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    let mut entries: Vec<_> = entries.filter_map(Result::ok).map(|e| e.path()).collect();
    entries.sort();
    for path in entries {
        if path.is_dir() {
            files_under(&path, out);
        } else {
            out.push(path);
        }
    }
}

fn main() {
    let web = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../web");
    let src = web.join("src");
    let list = web.join("vendor.txt");
    println!("cargo:rerun-if-changed={}", src.display());
    println!("cargo:rerun-if-changed={}", list.display());
    println!(
        "cargo:rerun-if-changed={}",
        web.join("package-lock.json").display()
    );
    let mut assets: Vec<(String, PathBuf)> = Vec::new();
    let mut app = Vec::new();
    files_under(&src, &mut app);
    for path in app {
        if let Ok(relative) = path.strip_prefix(&src) {
            let name = relative.to_string_lossy().replace('\\', "/");
            assets.push((format!("app/{name}"), path));
        }
    }
    let listed = std::fs::read_to_string(&list).unwrap_or_default();
    for line in listed.lines().map(str::trim) {
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let path = web.join("node_modules").join(line);
        println!("cargo:rerun-if-changed={}", path.display());
        if path.is_file() {
            assets.push((format!("vendor/{line}"), path));
        } else {
            println!(
                "cargo:warning=web/node_modules/{line} is missing (run `npm ci` in web/): the console will not load"
            );
        }
    }
    let mut code = String::from(
        "/// The embedded console files: `(path, bytes)`.\npub static ASSETS: &[(&str, &[u8])] = &[\n",
    );
    for (name, path) in &assets {
        let _ = writeln!(
            code,
            "    ({name:?}, include_bytes!({:?})),",
            path.canonicalize().unwrap_or_else(|_| path.clone())
        );
    }
    code.push_str("];\n");
    let out = PathBuf::from(std::env::var_os("OUT_DIR").unwrap_or_default()).join("web_assets.rs");
    if let Err(e) = std::fs::write(&out, code) {
        println!("cargo:warning=cannot write {}: {e}", out.display());
    }
}
