//! `hydrotwin serve --config FILE`: `assets/serve.toml` documents exactly the defaults the
//! binary runs with; a config with an unknown key or a bad value is refused with its line;
//! a config's sessions and tokens are what the server runs, flags win over the file, and the
//! logs are structured on stderr (`key=value`, or one JSON object a line). `hydrotwin --version` answers.

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "test code: a panic is the failure report"
)]

use hydrotwin::input::parse_toml;
use hydrotwin::serve::ServeConfig;
use serde_json::Value;
use std::io::{BufRead, BufReader, Read, Write};
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

mod common;

const BIN: &str = env!("CARGO_BIN_EXE_hydrotwin");

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("hydrotwin-config-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

#[test]
fn the_documented_defaults_are_the_defaults() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../assets/serve.toml");
    let text = std::fs::read_to_string(path).unwrap();
    let parsed: ServeConfig = parse_toml(path, &text).unwrap();
    assert_eq!(parsed, ServeConfig::cli_default());
}

#[test]
fn the_hub_s_documented_defaults_are_the_defaults_and_bad_hub_settings_are_refused() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../assets/hub.toml");
    let text = std::fs::read_to_string(path).unwrap();
    let parsed: hydrotwin::serve::hub::HubConfig = parse_toml(path, &text).unwrap();
    assert_eq!(parsed, hydrotwin::serve::hub::HubConfig::default());
    let dir = temp_dir("hub");
    for (args, expected) in [
        (vec!["hub"], "--nats URL and --site NAME"),
        (
            vec!["hub", "--nats", "nats://127.0.0.1:4222", "--site", "a site"],
            "site = \"a site\"",
        ),
        (
            vec![
                "hub",
                "--nats",
                "nats://127.0.0.1:4222",
                "--site",
                "s",
                "--name",
                "a.b",
            ],
            "server_name",
        ),
        (
            vec!["hub", "--nats", "nats://127.0.0.1:notaport", "--site", "s"],
            "site url",
        ),
    ] {
        let out = Command::new(BIN)
            .args(&args)
            .arg("--data-dir")
            .arg(&dir)
            .output()
            .unwrap();
        assert!(!out.status.success(), "{args:?}");
        let answer: Value = serde_json::from_slice(&out.stdout).unwrap();
        let message = answer["error"]["message"].as_str().unwrap();
        assert!(message.contains(expected), "{args:?}: {message}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_configs_are_refused_with_the_line() {
    let dir = temp_dir("bad");
    for (text, expected) in [
        ("bind = \"127.0.0.1:0\"\ncolour = \"red\"\n", "line 2"),
        ("control_rate_hz = 5.0\n", "control_rate_hz"),
        ("bind = \"nowhere\"\n", "line 1"),
        (
            "bind = \"127.0.0.1:0\"\n[[sessions]]\nmachine = \"bulldozer\"\n",
            "sessions[1]: machine",
        ),
        // The site bus: its names are subject tokens, its keys known.
        (
            "bind = \"127.0.0.1:0\"\n[site]\nurl = \"nats://127.0.0.1:4222\"\nsite = \"quarry north\"\nserver_name = \"a\"\n",
            "site = \"quarry north\"",
        ),
        (
            "bind = \"127.0.0.1:0\"\n[site]\nurl = \"nats://127.0.0.1:4222\"\nsite = \"q\"\nserver_name = \"a\"\ncreds = \"x\"\n",
            "line 6",
        ),
    ] {
        let file = dir.join("bad.toml");
        std::fs::write(&file, text).unwrap();
        let out = Command::new(BIN)
            .args(["serve", "--config"])
            .arg(&file)
            .arg("--data-dir")
            .arg(&dir)
            .output()
            .unwrap();
        assert!(!out.status.success(), "{text}");
        let answer: Value = serde_json::from_slice(&out.stdout).unwrap();
        let message = answer["error"]["message"].as_str().unwrap();
        assert!(message.contains(expected), "{text}: {message}");
    }
    let missing = Command::new(BIN)
        .args(["serve", "--config", "/nonexistent/hydrotwin.toml"])
        .output()
        .unwrap();
    assert!(!missing.status.success());
    // `--nats` needs the site's and this server's names.
    let half = Command::new(BIN)
        .args(["serve", "--nats", "nats://127.0.0.1:4222"])
        .output()
        .unwrap();
    // A usage error, in the JSON envelope (stdout is not a terminal here).
    assert_eq!(half.status.code(), Some(2));
    let said: Value = serde_json::from_slice(&half.stdout).unwrap();
    assert_eq!(said["error"]["kind"], "usage");
    let message = said["error"]["message"].as_str().unwrap();
    assert!(
        message.contains("--site") && message.contains("--server-name"),
        "{message}"
    );
    let version = Command::new(BIN).arg("--version").output().unwrap();
    assert!(version.status.success());
    assert!(
        String::from_utf8_lossy(&version.stdout)
            .contains(&format!("hydrotwin {}", env!("CARGO_PKG_VERSION")))
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_config_file_sets_the_sessions_and_tokens_and_flags_win() {
    let dir = temp_dir("good");
    let file = dir.join("serve.toml");
    std::fs::write(
        &file,
        r#"
bind = "127.0.0.1:9"          # overridden by --bind
stream_rate_hz = 25.0
anonymous_watch = false

[[tokens]]
token = "t-secret"
role = "trainer"
name = "tom"

[[sessions]]
machine = "excavator-cat215"
trainee = "tina"

[[sessions]]
machine = "feller-buncher-cat325"
scenario = "tree-cutting"
"#,
    )
    .unwrap();
    let mut command = Command::new(BIN);
    command
        .args(["serve", "--bind", "127.0.0.1:0", "--config"])
        .arg(&file)
        .arg("--data-dir")
        .arg(&dir);
    let (mut child, addr, log) = common::serving(command);
    assert!(
        log.iter().any(|l| l.contains("session started")
            && (l.contains("session=\"s2\"") || l.contains("session=s2"))),
        "structured session logs: {log:?}"
    );
    assert!(
        !dir.join("tokens.toml").exists(),
        "the config's tokens are used"
    );

    let get = |path: &str, token: Option<&str>| -> (u16, String) {
        let mut stream = std::net::TcpStream::connect(addr).unwrap();
        let auth = token
            .map(|t| format!("Authorization: Bearer {t}\r\n"))
            .unwrap_or_default();
        write!(
            stream,
            "GET {path} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n{auth}\r\n"
        )
        .unwrap();
        let mut response = String::new();
        stream.read_to_string(&mut response).unwrap();
        let status = response[9..12].parse().unwrap();
        let body = response
            .split("\r\n\r\n")
            .nth(1)
            .unwrap_or_default()
            .to_owned();
        (status, body)
    };
    assert_eq!(get("/api/sessions", None).0, 401, "anonymous_watch = false");
    let (status, body) = get("/api/sessions", Some("t-secret"));
    assert_eq!(status, 200);
    let sessions: Value = serde_json::from_str(&body).unwrap();
    let sessions = sessions["sessions"].as_array().unwrap();
    assert_eq!(sessions.len(), 2);
    assert_eq!(sessions[0]["trainee"], "tina");
    assert_eq!(sessions[1]["machine"], "feller-buncher-cat325");
    assert_eq!(sessions[1]["scenario"], "tree-cutting");

    let status = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(status.success());
    let deadline = Instant::now() + Duration::from_secs(20);
    let exit = loop {
        if let Some(exit) = child.try_wait().unwrap() {
            break exit;
        }
        assert!(Instant::now() < deadline, "the server did not stop");
        std::thread::sleep(Duration::from_millis(50));
    };
    assert!(exit.success());
    let _ = std::fs::remove_dir_all(&dir);
}

/// Issue 18 item 7: the tokens file `hydrotwin serve` generates is readable by its owner
/// only (it was 0644), and a server refuses to start on one that others may read.
#[test]
fn the_generated_tokens_file_is_private_and_a_readable_one_is_refused() {
    use std::os::unix::fs::PermissionsExt;
    let dir = temp_dir("tokens");
    let mut child = Command::new(BIN)
        .args(["serve", "--bind", "127.0.0.1:0", "--data-dir"])
        .arg(&dir)
        .stderr(Stdio::piped())
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    let stderr = child.stderr.take().unwrap();
    let mut lines = BufReader::new(stderr).lines();
    let serving = lines
        .by_ref()
        .map_while(Result::ok)
        .any(|l| l.contains("the console is at"));
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(serving, "the server started");
    let tokens = dir.join("tokens.toml");
    let mode = std::fs::metadata(&tokens).unwrap().permissions().mode() & 0o777;
    assert_eq!(mode, 0o600, "{mode:o}");

    std::fs::set_permissions(&tokens, std::fs::Permissions::from_mode(0o644)).unwrap();
    let refused = Command::new(BIN)
        .args(["serve", "--bind", "127.0.0.1:0", "--data-dir"])
        .arg(&dir)
        .output()
        .unwrap();
    assert!(!refused.status.success());
    let answer: Value = serde_json::from_slice(&refused.stdout).unwrap();
    let message = answer["error"]["message"].as_str().unwrap();
    assert!(message.contains("readable by others"), "{message}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// Issue 24 item 4: `log_format = "json"` in the config (or `--log-format json`, which wins
/// over it) makes every line on stderr one JSON object — the notices and the first start's
/// tokens too — with a timestamp, a level and the event's fields.
#[test]
fn json_logs_are_one_object_a_line_and_the_flag_wins_over_the_config() {
    let dir = temp_dir("json-logs");
    let file = dir.join("serve.toml");
    std::fs::write(&file, "log_format = \"json\"\n").unwrap();
    let start = |extra: &[&str]| {
        let mut command = Command::new(BIN);
        command
            .args(["serve", "--bind", "127.0.0.1:0", "--config"])
            .arg(&file)
            .arg("--data-dir")
            .arg(&dir)
            .args(extra);
        common::serving(command)
    };

    let (mut child, _, log) = start(&[]);
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(log.len() >= 4, "tokens and the session's start: {log:?}");
    let events: Vec<Value> = log
        .iter()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("{e}: {l}")))
        .collect();
    for e in &events {
        assert!(
            e["timestamp"].as_str().is_some_and(|t| t.ends_with('Z')),
            "{e}"
        );
        assert!(e["level"].is_string(), "{e}");
        assert!(e["fields"]["message"].is_string(), "{e}");
    }
    let roles: Vec<&str> = events
        .iter()
        .filter(|e| e["fields"]["message"] == "token created")
        .filter_map(|e| e["fields"]["role"].as_str())
        .collect();
    assert_eq!(roles.len(), 3, "a token per role: {roles:?}");
    assert!(
        events
            .iter()
            .any(|e| e["fields"]["message"] == "session started" && e["fields"]["session"] == "s1"),
        "{events:?}"
    );

    let (mut child, _, log) = start(&["--log-format", "text"]);
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(
        log.iter()
            .any(|l| l.contains("session started") && !l.starts_with('{')),
        "the flag wins: {log:?}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// The path of a file of the repository.
fn repo_file(path: &str) -> PathBuf {
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/..")).join(path)
}

/// Issue 24 item 5: `deploy/hydrotwin.service` passes `systemd-analyze verify` without a
/// warning (its binary pointed at the one built here), names what a real-time service
/// needs, and the command it starts — with `deploy/serve.toml` — serves.
#[test]
fn the_service_unit_verifies_and_its_command_serves() {
    let unit = std::fs::read_to_string(repo_file("deploy/hydrotwin.service")).unwrap();
    for needed in [
        "User=hydrotwin",
        "AmbientCapabilities=CAP_SYS_NICE",
        "LimitRTPRIO=",
        "MemoryMax=",
        "Environment=MALLOC_ARENA_MAX=2",
        "StateDirectory=hydrotwin",
        "RestrictRealtime=no",
    ] {
        assert!(unit.lines().any(|l| l.starts_with(needed)), "{needed}");
    }
    let users = std::fs::read_to_string(repo_file("deploy/hydrotwin.sysusers")).unwrap();
    assert!(
        users.lines().any(|l| l.starts_with("u hydrotwin ")),
        "{users}"
    );

    let dir = temp_dir("unit");
    let installed = dir.join("hydrotwin.service");
    std::fs::write(&installed, unit.replace("/usr/local/bin/hydrotwin", BIN)).unwrap();
    match Command::new("systemd-analyze")
        .arg("verify")
        .arg(&installed)
        .output()
    {
        Ok(out) => {
            let said = String::from_utf8_lossy(&out.stderr);
            assert!(out.status.success(), "systemd-analyze verify: {said}");
            assert!(
                !said.contains("hydrotwin.service"),
                "systemd-analyze verify warned: {said}"
            );
        }
        Err(e) => {
            assert!(
                std::env::var_os("CI").is_none(),
                "CI: systemd-analyze (Debian package systemd, scripts/test-packages.txt) is required: {e}"
            );
            eprintln!("skipped systemd-analyze verify: {e}");
        }
    }

    // The unit's command, with the data directory here and a loopback port for the test.
    let exec = unit
        .lines()
        .find_map(|l| l.strip_prefix("ExecStart="))
        .unwrap();
    let mut args: Vec<String> = exec.split_whitespace().skip(1).map(String::from).collect();
    let swap = |args: &mut Vec<String>, flag: &str, value: &str| {
        let at = args.iter().position(|a| a == flag).unwrap() + 1;
        args[at] = value.to_owned();
    };
    swap(
        &mut args,
        "--config",
        repo_file("deploy/serve.toml").to_str().unwrap(),
    );
    swap(&mut args, "--data-dir", dir.to_str().unwrap());
    args.extend(["--bind".into(), "127.0.0.1:0".into()]);
    let mut command = Command::new(BIN);
    command.args(&args);
    let (mut child, addr, log) = common::serving(command);
    let get = |path: &str| {
        let mut stream = std::net::TcpStream::connect(addr).unwrap();
        write!(
            stream,
            "GET {path} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n\r\n"
        )
        .unwrap();
        let mut response = String::new();
        stream.read_to_string(&mut response).unwrap();
        response
    };
    assert!(get("/healthz").starts_with("HTTP/1.1 200"));
    assert!(
        get("/api/sessions").starts_with("HTTP/1.1 401"),
        "deploy/serve.toml turns anonymous watching off"
    );
    assert!(
        log.iter().all(|l| l.starts_with('{')),
        "--log-format json: {log:?}"
    );
    child.kill().unwrap();
    child.wait().unwrap();
    let _ = std::fs::remove_dir_all(&dir);
}

/// Issue 24 item 5: the container file builds in two stages and runs as a user of its own
/// with lavapipe; every file it copies from the repository exists. (No container engine
/// runs here: its build is not tried.)
#[test]
fn the_container_file_is_two_stages_and_runs_unprivileged() {
    let file = std::fs::read_to_string(repo_file("deploy/Containerfile")).unwrap();
    let stages: Vec<&str> = file.split("\nFROM ").skip(1).collect();
    assert_eq!(stages.len(), 2, "a build stage and a run stage");
    let run = stages[1];
    assert!(
        run.contains("mesa-vulkan-drivers"),
        "lavapipe for snapshots"
    );
    assert!(run.contains("COPY --from=build /src/target/release/hydrotwin"));
    let user = run
        .lines()
        .find_map(|l| l.strip_prefix("USER "))
        .expect("a USER");
    assert_ne!(user.trim(), "root");
    assert!(run.contains("useradd --system"), "{run}");
    for line in file
        .lines()
        .filter(|l| l.starts_with("COPY ") && !l.contains("--from"))
    {
        let source = line.split_whitespace().nth(1).unwrap();
        assert!(repo_file(source).exists(), "{line}");
    }
    let ignored = std::fs::read_to_string(repo_file(".dockerignore")).unwrap();
    assert!(
        ignored.lines().any(|l| l == "target"),
        "the build context leaves target/ out"
    );
}

/// `{a,b}` groups expanded: `joystick.{x,y}.kd` → `joystick.x.kd`, `joystick.y.kd`.
fn expand(name: &str) -> Vec<String> {
    let Some(open) = name.find('{') else {
        return vec![name.to_owned()];
    };
    let close = open + name[open..].find('}').unwrap();
    name[open + 1..close]
        .split(',')
        .flat_map(|choice| expand(&format!("{}{choice}{}", &name[..open], &name[close + 1..])))
        .collect()
}

/// Issue 24 item 8: the README names the parameters by their real names — every name it
/// gives in backticks is one a session has, and it gives every one.
#[test]
fn the_readme_names_every_parameter_by_its_real_name() {
    let readme = std::fs::read_to_string(repo_file("README.md")).unwrap();
    let named: std::collections::BTreeSet<String> = readme
        .split('`')
        .skip(1)
        .step_by(2)
        .filter(|quoted| quoted.starts_with("joystick.") && !quoted.contains(' '))
        .flat_map(expand)
        .collect();
    let real: std::collections::BTreeSet<String> =
        hydrotwin::serve::parameters::Parameters::names()
            .into_iter()
            .collect();
    let unknown: Vec<&String> = named.difference(&real).collect();
    assert!(
        unknown.is_empty(),
        "the README names what is none: {unknown:?}"
    );
    let missing: Vec<&String> = real.difference(&named).collect();
    assert!(missing.is_empty(), "the README leaves out {missing:?}");
}

/// Issue 24 item 5: what the unit grants is what the loops need. Started as an unprivileged
/// user (as `User=` does) with `CAP_SYS_NICE` ambient and nothing else (as
/// `AmbientCapabilities=` with `CapabilityBoundingSet=`), a session's loop runs under
/// SCHED_FIFO; without it (and no real-time limit) at normal priority, and it says so.
/// Changing user needs root with CAP_SYS_NICE, as systemd has; elsewhere the test says it
/// did not run. (The
/// unit's `LimitRTPRIO=` is the other way in; raising that limit here needs
/// CAP_SYS_RESOURCE, which this machine does not give.)
#[test]
fn the_unit_s_capability_gives_the_loops_sched_fifo_as_an_unprivileged_user() {
    let root = Command::new("id")
        .arg("-u")
        .output()
        .is_ok_and(|o| String::from_utf8_lossy(&o.stdout).trim() == "0");
    // CAP_SYS_NICE is capability 23: to hand it on, this process must hold it.
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    let holds_sys_nice = status
        .lines()
        .find_map(|l| l.strip_prefix("CapEff:"))
        .and_then(|hex| u64::from_str_radix(hex.trim(), 16).ok())
        .is_some_and(|caps| caps & (1 << 23) != 0);
    if !(root && holds_sys_nice) {
        eprintln!("not root with CAP_SYS_NICE: cannot start the server as another user; not run");
        return;
    }
    let realtime_with = |caps: &[&str], name: &str| -> (bool, Vec<String>) {
        use std::os::unix::fs::PermissionsExt;
        let dir = temp_dir(name);
        std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o777)).unwrap();
        let mut command = Command::new("setpriv");
        command
            .args(["--reuid=65534", "--regid=65534", "--clear-groups"])
            .args(caps)
            .arg("--")
            .arg(BIN)
            .args(["serve", "--bind", "127.0.0.1:0", "--data-dir"])
            .arg(&dir);
        let (mut child, addr, log) = common::serving(command);
        let deadline = Instant::now() + Duration::from_secs(10);
        let realtime = loop {
            let mut stream = std::net::TcpStream::connect(addr).unwrap();
            write!(
                stream,
                "GET /api/sessions HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n\r\n"
            )
            .unwrap();
            let mut response = String::new();
            stream.read_to_string(&mut response).unwrap();
            let body: Value =
                serde_json::from_str(response.split("\r\n\r\n").nth(1).unwrap()).unwrap();
            if let Some(r) = body["sessions"][0]["status"]["realtime"].as_bool() {
                break r;
            }
            assert!(Instant::now() < deadline, "no status: {body}");
            std::thread::sleep(Duration::from_millis(100));
        };
        child.kill().unwrap();
        child.wait().unwrap();
        let _ = std::fs::remove_dir_all(&dir);
        (realtime, log)
    };
    let (granted, _) = realtime_with(
        &[
            "--inh-caps=-all,+sys_nice",
            "--ambient-caps=+sys_nice",
            "--bounding-set=-all,+sys_nice",
        ],
        "cap",
    );
    assert!(granted, "CAP_SYS_NICE alone gives the loop SCHED_FIFO");
    let limit = std::fs::read_to_string("/proc/self/limits").unwrap();
    let rtprio_zero = limit
        .lines()
        .find(|l| l.starts_with("Max realtime priority"))
        .is_some_and(|l| l.split_whitespace().nth(3) == Some("0"));
    if rtprio_zero {
        let (plain, log) = realtime_with(&["--inh-caps=-all", "--bounding-set=-all"], "plain");
        assert!(
            !plain,
            "without the capability nor a limit: normal priority"
        );
        assert!(
            log.iter().any(|l| l.contains("runs at normal priority")),
            "and it says so: {log:?}"
        );
    }
}
