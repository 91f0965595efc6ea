//! A real `nats-server` for the site tests (Debian's, `scripts/test-packages.txt`): one node
//! or a three-node cluster on loopback, each on ports of its own, killed when dropped.

#![allow(dead_code, reason = "each test file uses its part")]
#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "test code: a panic is the failure report"
)]

use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// A `nats-server` on a loopback port of its own, JetStream on, killed when dropped.
pub struct Bus {
    /// Its client port.
    pub port: u16,
    /// Its JetStream store (and room for a test's files).
    pub dir: PathBuf,
    child: Option<Child>,
    /// Its cluster flags, for a node of a cluster.
    cluster: Vec<String>,
}

/// A free loopback port.
pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

impl Bus {
    /// A free port and a store for a bus not started yet; `None` (and a note) where
    /// `nats-server` is not installed, which fails under `CI`.
    pub fn new(name: &str) -> Option<Self> {
        let here = Command::new("nats-server")
            .arg("--version")
            .output()
            .is_ok_and(|o| o.status.success());
        assert!(
            here || std::env::var_os("CI").is_none(),
            "CI: nats-server (Debian package nats-server, scripts/test-packages.txt) is required"
        );
        if !here {
            eprintln!("skipped: nats-server is not installed");
            return None;
        }
        let port = free_port();
        let dir = std::env::temp_dir().join(format!(
            "hydrotwin-site-{name}-{}-{port}",
            std::process::id()
        ));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        Some(Self {
            port,
            dir,
            child: None,
            cluster: Vec::new(),
        })
    }

    /// Three nodes of one cluster (`--cluster_name`, routes to one another), not started.
    pub fn cluster(name: &str) -> Option<[Self; 3]> {
        let mut nodes = [
            Self::new(&format!("{name}-a"))?,
            Self::new(&format!("{name}-b"))?,
            Self::new(&format!("{name}-c"))?,
        ];
        let routes = [free_port(), free_port(), free_port()];
        for (i, node) in nodes.iter_mut().enumerate() {
            let others: Vec<String> = (0..3)
                .filter(|j| *j != i)
                .map(|j| format!("nats://127.0.0.1:{}", routes[j]))
                .collect();
            node.cluster = vec![
                "--name".into(),
                format!("{name}-{i}"),
                "--cluster_name".into(),
                name.into(),
                "--cluster".into(),
                format!("nats://127.0.0.1:{}", routes[i]),
                "--routes".into(),
                others.join(","),
            ];
        }
        Some(nodes)
    }

    pub fn url(&self) -> String {
        format!("nats://127.0.0.1:{}", self.port)
    }

    /// Starts it and waits until it takes connections.
    pub fn start(&mut self) {
        let child = Command::new("nats-server")
            .args([
                "-a",
                "127.0.0.1",
                "-p",
                &self.port.to_string(),
                "-js",
                "-sd",
            ])
            .arg(&self.dir)
            .args(&self.cluster)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        self.child = Some(child);
        let deadline = Instant::now() + Duration::from_secs(10);
        while std::net::TcpStream::connect(("127.0.0.1", self.port)).is_err() {
            assert!(Instant::now() < deadline, "nats-server did not start");
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    /// Kills it (SIGKILL: the bus gone, not shut down).
    pub fn kill(&mut self) {
        if let Some(mut child) = self.child.take() {
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}

impl Drop for Bus {
    fn drop(&mut self) {
        self.kill();
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}
