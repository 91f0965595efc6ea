//! The console's files over HTTP: the page for every console route, the console's modules,
//! only the listed third-party files, from the binary or (`web_dir`) from disk.

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "test code: a panic is the failure report"
)]

use hydrotwin::serve::{ServeConfig, start};
use std::path::PathBuf;

mod common;
use common::http;

fn config() -> ServeConfig {
    ServeConfig {
        bind: "127.0.0.1:0".parse().unwrap(),
        sessions: Vec::new(),
        ..ServeConfig::default()
    }
}

#[tokio::test]
async fn the_built_in_console_is_served() {
    let server = start(config()).await.unwrap();
    let addr = server.addr;
    for route in ["/", "/sessions/s7", "/recordings/3"] {
        let page = http(addr, "GET", route, "", "").await;
        assert_eq!(page.status, 200, "{route}");
        assert!(
            page.headers.contains("text/html"),
            "{route}: {}",
            page.headers
        );
        let text = String::from_utf8_lossy(&page.body);
        assert!(
            text.contains("<script type=\"importmap\">") && text.contains("/app/main.js"),
            "{route}"
        );
    }
    let module = http(addr, "GET", "/app/main.js", "", "").await;
    assert_eq!(module.status, 200);
    assert!(
        module.headers.contains("text/javascript"),
        "{}",
        module.headers
    );
    // Every module the import map names is there.
    for vendor in [
        "/vendor/three/build/three.module.js",
        "/vendor/three/build/three.core.js",
        "/vendor/three/examples/jsm/loaders/GLTFLoader.js",
        "/vendor/three/examples/jsm/controls/OrbitControls.js",
        "/vendor/uplot/dist/uPlot.esm.js",
        "/vendor/uplot/dist/uPlot.min.css",
    ] {
        let file = http(addr, "GET", vendor, "", "").await;
        assert_eq!(file.status, 200, "{vendor}");
        assert!(!file.body.is_empty(), "{vendor}");
    }
    // What is not listed is not served, and the API's 404s stay JSON.
    for missing in [
        "/vendor/three/package.json",
        "/app/nothing.js",
        "/vendor/../Cargo.toml",
    ] {
        let answer = http(addr, "GET", missing, "", "").await;
        assert_eq!(answer.status, 404, "{missing}");
    }
    let api = http(addr, "GET", "/api/sessions/none", "", "").await;
    assert_eq!(api.status, 404);
    assert_eq!(api.json()["error"]["kind"], "not_found");
    let me = http(addr, "GET", "/api/me", "", "").await.json();
    assert_eq!(me["role"], "anonymous");
    let library = http(addr, "GET", "/api/library", "", "").await.json();
    assert!(library["machines"].as_array().unwrap().len() == 2);
    assert!(
        library["scenarios"]
            .as_array()
            .unwrap()
            .iter()
            .any(|s| s["name"] == "rock-tracking-reflection"
                && s["machine"] == "feller-buncher-cat325")
    );
    server.shutdown().await;
}

#[tokio::test]
async fn a_web_directory_is_served_from_disk() {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("serve-web-dir");
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(dir.join("src")).unwrap();
    std::fs::create_dir_all(dir.join("node_modules/lib")).unwrap();
    std::fs::write(dir.join("src/index.html"), "<p>edited on disk</p>").unwrap();
    std::fs::write(dir.join("vendor.txt"), "lib/lib.js\n").unwrap();
    std::fs::write(dir.join("node_modules/lib/lib.js"), "export {};").unwrap();
    std::fs::write(dir.join("node_modules/lib/secret.txt"), "no").unwrap();
    let server = start(ServeConfig {
        web_dir: Some(dir.clone()),
        ..config()
    })
    .await
    .unwrap();
    let addr = server.addr;
    let page = http(addr, "GET", "/sessions/s1", "", "").await;
    assert_eq!(String::from_utf8_lossy(&page.body), "<p>edited on disk</p>");
    std::fs::write(dir.join("src/index.html"), "<p>edited again</p>").unwrap();
    let page = http(addr, "GET", "/", "", "").await;
    assert_eq!(
        String::from_utf8_lossy(&page.body),
        "<p>edited again</p>",
        "read per request"
    );
    assert_eq!(
        http(addr, "GET", "/vendor/lib/lib.js", "", "").await.status,
        200
    );
    assert_eq!(
        http(addr, "GET", "/vendor/lib/secret.txt", "", "")
            .await
            .status,
        404
    );
    server.shutdown().await;
}

/// The schema `schema` gives the value at `path` (object properties, through `$ref`s into
/// `$defs` and the `anyOf` of an optional field), or `None`.
fn schema_at<'a>(
    root: &'a serde_json::Value,
    mut schema: &'a serde_json::Value,
    path: &[&str],
) -> Option<&'a serde_json::Value> {
    for field in path {
        let mut resolved = schema;
        loop {
            if let Some(name) = resolved["$ref"].as_str() {
                resolved = &root["$defs"][name.strip_prefix("#/$defs/")?];
            } else if let Some(inner) = resolved["anyOf"]
                .as_array()
                .and_then(|a| a.iter().find(|s| s["type"] != "null"))
            {
                resolved = inner;
            } else {
                break;
            }
        }
        schema = resolved["properties"].get(*field)?;
    }
    Some(schema)
}

/// The console reads each topic through the topics' generated schemas: every field the
/// session view takes from a message (`value.a?.b` in `onMessage`'s cases of
/// `web/src/session.js`, and the base's pose that `twin.js` `setBase` destructures) is in
/// that topic's schema (`hydrotwin::topics`), so a renamed struct field fails here rather
/// than in a supervisor's browser.
#[test]
fn the_console_reads_only_fields_the_topics_schemas_have() {
    use hydrotwin::topics::Topic;
    let web = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../web/src");
    let session = std::fs::read_to_string(web.join("session.js")).unwrap();
    let handler = session
        .split("onMessage:")
        .nth(1)
        .and_then(|rest| rest.split("default:").next())
        .expect("session.js has onMessage's switch");
    let mut read: Vec<(Topic, Vec<String>)> = Vec::new();
    for case in handler.split("case '").skip(1) {
        let (name, block) = case.split_once('\'').unwrap();
        let topic = Topic::from_name(name).unwrap_or_else(|| panic!("{name} is not a topic"));
        let block = block.split("break;").next().unwrap();
        for (at, _) in block.match_indices("value") {
            let before = block[..at].chars().next_back();
            if before.is_some_and(|c| c.is_alphanumeric() || c == '_' || c == '.') {
                continue;
            }
            let chain: String = block[at + "value".len()..]
                .chars()
                .take_while(|c| c.is_alphanumeric() || matches!(c, '_' | '.' | '?'))
                .collect();
            let path: Vec<String> = chain
                .split('.')
                .map(|s| s.trim_end_matches('?').to_owned())
                .filter(|s| !s.is_empty())
                .collect();
            if !path.is_empty() {
                read.push((topic, path));
            }
        }
    }
    let twin = std::fs::read_to_string(web.join("twin.js")).unwrap();
    let set_base = twin
        .split("setBase(base) {")
        .nth(1)
        .expect("twin.js setBase");
    let pattern = set_base
        .split("const {")
        .nth(1)
        .and_then(|p| p.split("} = base;").next())
        .expect("setBase destructures the base");
    for key in pattern.split(',').filter_map(|e| e.split(':').next()) {
        read.push((Topic::Tip, vec!["base".into(), key.trim().to_owned()]));
    }
    assert!(read.len() >= 18, "{read:?}");
    let topics: std::collections::BTreeSet<Topic> = read.iter().map(|(t, _)| *t).collect();
    assert!(topics.len() >= 10, "{topics:?}");
    for (topic, path) in &read {
        let schema = topic.schema();
        let path: Vec<&str> = path.iter().map(String::as_str).collect();
        assert!(
            schema_at(&schema, &schema, &path).is_some(),
            "the console reads {}.{} of {}, which its schema {} does not have",
            topic.name(),
            path.join("."),
            topic.name(),
            topic.schema_name()
        );
    }
}
