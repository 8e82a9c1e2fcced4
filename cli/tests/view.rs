//! `flatland view --demo` in a real browser: headless Chromium (Debian's
//! `chromium`) driven by Playwright (`playwright-core` from npm, with
//! `executablePath`), on loopback. The script is `browser/view.mjs`; its
//! screenshots stay in `target/view-shots/`.
//!
//! What it needs is installed when missing, as the Python tests do theirs:
//! playwright-core under `target/browser` with npm, and chromium with
//! apt-get when this runs as root (`.ci/run` installs both first).

#![allow(clippy::unwrap_used, clippy::expect_used, missing_docs)]

mod common;

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;

use common::{Proc, free_port, signal, wait_exit};
use serde_json::Value;

/// playwright-core's version, pinned: the script is written against it.
const PLAYWRIGHT: &str = "playwright-core@1.66.0";

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .into()
}

fn chromium() -> PathBuf {
    let path = std::env::var_os("CHROMIUM")
        .map_or_else(|| PathBuf::from("/usr/bin/chromium"), PathBuf::from);
    if path.exists() {
        return path;
    }
    // Debian's package, as .ci/run installs it; only as root.
    let root_user = Command::new("id")
        .arg("-u")
        .output()
        .is_ok_and(|o| o.stdout.starts_with(b"0"));
    assert!(
        root_user,
        "{} is missing: install Debian's chromium (apt-get install chromium), or set CHROMIUM",
        path.display()
    );
    for args in [
        vec!["update", "-qq"],
        vec!["install", "-y", "-qq", "chromium"],
    ] {
        let ok = Command::new("apt-get")
            .args(&args)
            .env("DEBIAN_FRONTEND", "noninteractive")
            .status()
            .is_ok_and(|s| s.success());
        assert!(ok, "apt-get {} failed", args.join(" "));
    }
    assert!(path.exists(), "apt-get installed no {}", path.display());
    path
}

fn playwright() -> PathBuf {
    let dir = root().join("target").join("browser");
    if !dir
        .join("node_modules/playwright-core/package.json")
        .exists()
    {
        std::fs::create_dir_all(&dir).unwrap();
        let ok = Command::new("npm")
            .args(["install", "--no-audit", "--no-fund", "--silent", "--prefix"])
            .arg(&dir)
            .arg(PLAYWRIGHT)
            .status()
            .expect("npm (Node.js) is needed for the browser test");
        assert!(ok.success(), "npm install {PLAYWRIGHT} failed");
    }
    dir
}

/// Start `flatland view --demo` and wait for its page's address.
fn demo() -> (Proc, String) {
    let mut child = Proc(
        Command::new(env!("CARGO_BIN_EXE_flatland"))
            .args(["view", "--demo", "--http"])
            .arg(format!("127.0.0.1:{}", free_port()))
            .arg("--zenoh-port")
            .arg(free_port().to_string())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .unwrap(),
    );
    let stdout = child.0.stdout.take().unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stdout).lines().map_while(Result::ok) {
            eprintln!("view: {line}");
            if let Some(url) = line.strip_prefix("view: ") {
                let _ = tx.send(url.to_string());
            }
        }
    });
    let url = rx
        .recv_timeout(Duration::from_secs(30))
        .expect("flatland view --demo printed no address");
    (child, url)
}

#[test]
fn the_demo_in_a_real_browser_moves_takes_reach_and_shows_the_hold() {
    let (chromium, modules) = (chromium(), playwright());
    let shots = root().join("target").join("view-shots");
    std::fs::create_dir_all(&shots).unwrap();
    let (mut view, url) = demo();
    let out = Command::new("node")
        .arg(root().join("cli/tests/browser/view.mjs"))
        .arg(&url)
        .arg(&shots)
        .env("PLAYWRIGHT_DIR", &modules)
        .env("CHROMIUM", &chromium)
        .stderr(Stdio::inherit())
        .output()
        .expect("node");
    let text = String::from_utf8_lossy(&out.stdout);
    eprintln!("browser: {text}");
    let r: Value = serde_json::from_str(text.trim().lines().last().unwrap_or("{}"))
        .unwrap_or_else(|e| panic!("the script's output is not JSON ({e}): {text}"));
    assert!(
        r["failure"].is_null(),
        "the browser script failed: {}",
        r["failure"]
    );
    assert_eq!(r["errors"], serde_json::json!([]), "the page logged errors");
    // The disk moved between the two screenshots, and they differ.
    let (a, b) = (&r["disk"][0], &r["disk"][1]);
    let moved = (a[0].as_f64().unwrap() - b[0].as_f64().unwrap())
        .hypot(a[1].as_f64().unwrap() - b[1].as_f64().unwrap());
    assert!(moved > 0.5, "the disk moved {moved} cm in 0.3 s: {a} {b}");
    assert_eq!(r["screenshots_differ"], true);
    // "reach" was taken by the bridge (its status shows the goal) and the
    // page shows it; stopping the planner shows the hold within a second.
    assert!(r["reach_shown_ms"].as_f64().unwrap() < 5000.0);
    let hold = r["hold_shown_ms"].as_f64().unwrap();
    assert!(hold <= 1000.0, "the hold showed after {hold} ms");
    assert!(
        r["alert"].as_str().unwrap().contains("holding"),
        "{}",
        r["alert"]
    );
    assert!(r["plans_again_ms"].as_f64().is_some());
    assert!(r["fps"].as_f64().unwrap() > 0.0);
    for f in [
        "view-1.png",
        "view-2.png",
        "view-reach.png",
        "view-hold.png",
    ] {
        assert!(shots.join(f).metadata().unwrap().len() > 10_000, "{f}");
    }
    signal(view.0.id(), "-TERM");
    let status = wait_exit(&mut view.0, Duration::from_secs(15));
    assert!(
        status.is_some_and(|s| s.success()),
        "view --demo on SIGTERM: {status:?}"
    );
}
