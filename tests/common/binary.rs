//! The real `deformd` binary in tests: a command with a clean environment,
//! the URL it prints once bound, and waiting for readiness.

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::Duration;

/// `deformd` on 127.0.0.1:0 over `data_dir`, inheriting no `DEFORMD_*`
/// variable of the test's environment; stdout and stderr piped.
pub fn deformd(data_dir: &Path) -> Command {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_deformd"));
    for (k, _) in std::env::vars().filter(|(k, _)| k.starts_with("DEFORMD_")) {
        cmd.env_remove(k);
    }
    cmd.env("DEFORMD_BIND", "127.0.0.1:0")
        .env("DEFORMD_DATA_DIR", data_dir)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    cmd
}

/// The address of the binary's first stdout line, `listening on http://ADDR`.
pub fn listening_addr(child: &mut Child) -> String {
    let mut out = BufReader::new(child.stdout.take().expect("piped stdout"));
    let mut line = String::new();
    out.read_line(&mut line).unwrap();
    line.trim()
        .strip_prefix("listening on http://")
        .unwrap_or_else(|| panic!("first line: {line:?}"))
        .to_string()
}

/// Start `cmd`; the child and its base URL.
pub fn start(mut cmd: Command) -> (Child, String) {
    let mut child = cmd.spawn().expect("spawn deformd");
    let addr = listening_addr(&mut child);
    (child, format!("http://{addr}"))
}

/// Wait until `/ready` answers 200 (at most 6 s).
pub async fn wait_ready(c: &reqwest::Client, url: &str) {
    for _ in 0..300 {
        if let Ok(r) = c.get(format!("{url}/ready")).send().await {
            if r.status() == 200 {
                return;
            }
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    panic!("not ready");
}
