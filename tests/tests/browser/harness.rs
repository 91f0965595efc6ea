//! The browser harness of the console's tests and benchmark: chromedriver and a fresh
//! headless Chromium (SwiftShader WebGL2, a closed network), driven with fantoccini.

#![allow(dead_code, reason = "the tests and the benchmark each use some of it")]

use fantoccini::wd::WebDriverCompatibleCommand;
use fantoccini::{Client, ClientBuilder, Locator};
use serde_json::{Value, json};
use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// Chromium's flags for a closed network and a CPU-only WebGL2 (SwiftShader).
pub const CHROMIUM_FLAGS: [&str; 10] = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--enable-unsafe-swiftshader",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--window-size=1280,1100",
];

fn find(program: &str) -> Option<PathBuf> {
    std::env::var_os("PATH").and_then(|paths| {
        std::env::split_paths(&paths)
            .map(|dir| dir.join(program))
            .find(|p| p.is_file())
    })
}

/// chromedriver's legacy log endpoint: the browser's console and network errors.
#[derive(Debug)]
struct BrowserLog;

impl WebDriverCompatibleCommand for BrowserLog {
    fn endpoint(
        &self,
        base_url: &url::Url,
        session_id: Option<&str>,
    ) -> Result<url::Url, url::ParseError> {
        base_url.join(&format!(
            "session/{}/se/log",
            session_id.unwrap_or_default()
        ))
    }

    fn method_and_body(&self, _: &url::Url) -> (http::Method, Option<String>) {
        (
            http::Method::POST,
            Some(json!({"type": "browser"}).to_string()),
        )
    }
}

pub struct Browser {
    pub client: Client,
    driver: std::process::Child,
    profile: PathBuf,
}

impl Browser {
    /// Starts chromedriver and a fresh headless Chromium; `None` (skipped) where either is
    /// missing and `CI` is not set.
    pub async fn start() -> Option<Browser> {
        Self::start_with(&[]).await
    }

    /// [`Browser::start`] with `extra` flags for Chromium.
    pub async fn start_with(extra: &[&str]) -> Option<Browser> {
        let chromium = find("chromium").or_else(|| find("chromium-browser"));
        let driver = find("chromedriver");
        let (Some(chromium), Some(driver)) = (chromium, driver) else {
            assert!(
                std::env::var_os("CI").is_none(),
                "CI is set and Chromium or chromedriver is missing (apt-get install chromium chromium-driver)"
            );
            eprintln!("skipped: no chromium or chromedriver on PATH");
            return None;
        };
        let port = std::net::TcpListener::bind("127.0.0.1:0")
            .unwrap()
            .local_addr()
            .unwrap()
            .port();
        let child = std::process::Command::new(driver)
            .arg(format!("--port={port}"))
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
            .expect("chromedriver starts");
        let deadline = Instant::now() + Duration::from_secs(20);
        while tokio::net::TcpStream::connect(("127.0.0.1", port))
            .await
            .is_err()
        {
            assert!(Instant::now() < deadline, "chromedriver did not listen");
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
        let profile =
            std::env::temp_dir().join(format!("hydrotwin-chromium-{}-{port}", std::process::id()));
        let mut args: Vec<String> = CHROMIUM_FLAGS.iter().map(|s| (*s).to_owned()).collect();
        args.extend(extra.iter().map(|s| (*s).to_owned()));
        args.push(format!("--user-data-dir={}", profile.display()));
        let capabilities = json!({
            "browserName": "chrome",
            "goog:chromeOptions": {"binary": chromium, "args": args},
            "goog:loggingPrefs": {"browser": "ALL"},
        });
        let Value::Object(capabilities) = capabilities else {
            unreachable!()
        };
        let client = ClientBuilder::new(hyper_util::client::legacy::connect::HttpConnector::new())
            .capabilities(capabilities)
            .connect(&format!("http://127.0.0.1:{port}"))
            .await
            .expect("a chromedriver session");
        Some(Browser {
            client,
            driver: child,
            profile,
        })
    }

    /// The browser's log since the last call: `(level, message)`.
    pub async fn log(&self) -> Vec<(String, String)> {
        let entries = self
            .client
            .issue_cmd(BrowserLog)
            .await
            .expect("the browser log");
        entries
            .as_array()
            .into_iter()
            .flatten()
            .map(|e| {
                (
                    e["level"].as_str().unwrap_or("").to_owned(),
                    e["message"].as_str().unwrap_or("").to_owned(),
                )
            })
            .collect()
    }

    /// Evaluates `expression` in the page until it is truthy; returns its value.
    pub async fn wait_for(&self, what: &str, expression: &str, limit: Duration) -> Value {
        let deadline = Instant::now() + limit;
        let script = format!("try {{ return ({expression}); }} catch (e) {{ return null; }}");
        loop {
            let value = self.client.execute(&script, vec![]).await.unwrap();
            let truthy = match &value {
                Value::Null => false,
                Value::Bool(b) => *b,
                Value::Number(n) => n.as_f64() != Some(0.0),
                Value::String(s) => !s.is_empty(),
                _ => true,
            };
            if truthy {
                return value;
            }
            assert!(
                Instant::now() < deadline,
                "{what}: `{expression}` was not true within {limit:?}"
            );
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    }

    pub async fn eval(&self, expression: &str) -> Value {
        self.client
            .execute(&format!("return ({expression});"), vec![])
            .await
            .unwrap()
    }

    pub async fn click(&self, testid: &str) {
        self.client
            .find(Locator::Css(&format!("[data-testid={testid:?}]")))
            .await
            .unwrap_or_else(|e| panic!("no [data-testid={testid}]: {e}"))
            .click()
            .await
            .unwrap();
    }

    pub async fn text(&self, testid: &str) -> String {
        self.eval(&format!(
            "document.querySelector('[data-testid={testid:?}]')?.textContent ?? ''"
        ))
        .await
        .as_str()
        .unwrap_or("")
        .to_owned()
    }

    /// Signs in through the header's form and waits for the identity to show the role.
    pub async fn sign_in(&self, token: &str, role: &str) {
        let field = self
            .client
            .find(Locator::Css("[data-testid=token]"))
            .await
            .unwrap();
        field.send_keys(token).await.unwrap();
        self.click("sign-in").await;
        self.wait_for(
            "signed in",
            &format!(
                "document.querySelector('[data-testid=identity]')?.textContent.startsWith({role:?})"
            ),
            Duration::from_secs(10),
        )
        .await;
    }

    /// Opens `path` on the server and waits for the console to have rendered it.
    pub async fn open(&self, addr: SocketAddr, path: &str) {
        self.client
            .goto(&format!("http://{addr}{path}"))
            .await
            .unwrap();
        self.wait_for(
            "ready",
            "window.__hydrotwin && window.__hydrotwin.ready",
            Duration::from_secs(20),
        )
        .await;
    }

    /// Sizes the window so that a page's viewport is `width`×`height` CSS px (the headless
    /// window has chrome of its own).
    pub async fn viewport(&self, width: i64, height: i64) {
        let chrome = self
            .eval("[outerWidth - innerWidth, outerHeight - innerHeight]")
            .await;
        let (dw, dh) = (chrome[0].as_i64().unwrap(), chrome[1].as_i64().unwrap());
        self.client
            .set_window_size((width + dw) as u32, (height + dh) as u32)
            .await
            .unwrap();
        // The page sees the new size a moment later.
        self.wait_for(
            "the viewport",
            &format!("innerWidth === {width} && innerHeight === {height}"),
            Duration::from_secs(5),
        )
        .await;
    }

    /// Waits for the session view's stream to be connected, with its services.
    pub async fn connected(&self) {
        self.wait_for(
            "connected",
            "window.__hydrotwin.live && window.__hydrotwin.live.connected && window.__hydrotwin.stream.services.size > 0",
            Duration::from_secs(20),
        )
        .await;
    }

    /// Takes the lease and enables the session, as an operator does.
    pub async fn take_the_lease_and_enable(&self) {
        self.connected().await;
        self.click("lease-acquire").await;
        self.wait_for(
            "the lease",
            "window.__hydrotwin.live.leaseHeld",
            Duration::from_secs(10),
        )
        .await;
        self.click("enable").await;
        self.wait_for(
            "enabled",
            "['timed_out', 'running'].includes(window.__hydrotwin.live.safety)",
            Duration::from_secs(10),
        )
        .await;
    }

    /// Ends the WebDriver session (Chromium quits); the rest is [`Drop`]'s.
    pub async fn close(self) {
        let _ = self.client.clone().close().await;
    }
}

impl Drop for Browser {
    fn drop(&mut self) {
        // Also after a panic: end chromedriver and any Chromium it left.
        let _ = self.driver.kill();
        let _ = self.driver.wait();
        let _ = std::process::Command::new("pkill")
            .args(["-f", &self.profile.display().to_string()])
            .stderr(std::process::Stdio::null())
            .status();
        let _ = std::fs::remove_dir_all(&self.profile);
    }
}
