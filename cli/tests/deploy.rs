//! Every file in deploy/ is what it claims: the zenoh configs load (zenoh
//! refuses unknown keys in its access control, so a typo fails here), the
//! service and bridge TOMLs parse into our configs, the one-machine service
//! file is exactly the defaults, the systemd units name files that exist,
//! and make-users.sh writes a private dictionary.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};

fn deploy() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../deploy")
}

fn files(ext: &str) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut dirs = vec![deploy()];
    while let Some(d) = dirs.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                dirs.push(p);
            } else if p.extension().is_some_and(|x| x == ext) {
                out.push(p);
            }
        }
    }
    out.sort();
    out
}

/// The strings of a JSON list.
fn strings(v: &serde_json::Value) -> impl Iterator<Item = &str> {
    v.as_array()
        .into_iter()
        .flatten()
        .filter_map(serde_json::Value::as_str)
}

#[test]
fn every_zenoh_config_loads_with_the_lease_and_size_limit() {
    let all = files("json5");
    assert!(all.len() >= 13, "{all:?}");
    for p in all {
        let c = zenoh::Config::from_file(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
        let get = |k: &str| {
            c.get_json(k)
                .unwrap_or_else(|e| panic!("{}: {k}: {e}", p.display()))
        };
        assert_eq!(get("transport/link/tx/lease"), "500", "{}", p.display());
        assert_eq!(
            get("transport/link/rx/max_message_size"),
            "1048576",
            "{}",
            p.display()
        );
        assert_eq!(
            get("scouting/multicast/enabled"),
            "false",
            "{}",
            p.display()
        );
        assert_eq!(
            get("transport/link/tls/enable_mtls"),
            "true",
            "{}",
            p.display()
        );
        // QUIC only: zenoh's tls/ link can crash a node when a link closes
        // under traffic (deploy/README.md, "Why QUIC").
        assert_eq!(
            get("transport/link/protocols"),
            "[\"quic\"]",
            "{}",
            p.display()
        );
        let mode: String = serde_json::from_str(&get("mode")).unwrap();
        for k in ["listen/endpoints", "connect/endpoints"] {
            // A list, or zenoh's default per mode ({router: [..], ..}):
            // then the node's own mode's.
            let v: serde_json::Value = serde_json::from_str(&get(k)).unwrap();
            let eps: Vec<&str> = match &v {
                serde_json::Value::Object(m) => {
                    m.get(&mode).into_iter().flat_map(strings).collect()
                }
                v => strings(v).collect(),
            };
            assert!(
                eps.iter().all(|e| e.starts_with("quic/")),
                "{}: {k}: {eps:?}",
                p.display()
            );
        }
        if get("mode") == "\"router\"" {
            assert_eq!(get("access_control/enabled"), "true", "{}", p.display());
            assert_eq!(
                get("access_control/default_permission"),
                "\"deny\"",
                "{}",
                p.display()
            );
        }
    }
}

#[derive(Debug, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct ServiceFile {
    server: flatland_server::ServerConfig,
}

#[derive(Debug, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct BridgeFile {
    bridge: flatland_bridge::BridgeConfig,
    udp: flatland_bridge::UdpRigConfig,
}

#[test]
fn every_toml_parses_and_the_one_machine_file_is_the_defaults() {
    for p in files("toml") {
        let text = std::fs::read_to_string(&p).unwrap();
        if text.contains("[udp]") {
            let b: BridgeFile =
                toml::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
            b.bridge.validate().unwrap();
            assert_eq!(b.bridge.rig, "rig1");
            assert!(b.udp.camera_listen.ip().is_loopback(), "{}", p.display());
        } else {
            let s: ServiceFile =
                toml::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
            s.server
                .validate()
                .unwrap_or_else(|e| panic!("{}: {e}", p.display()));
        }
    }
    let text = std::fs::read_to_string(deploy().join("one-machine/flatland.toml")).unwrap();
    let s: ServiceFile = toml::from_str(&text).unwrap();
    assert_eq!(s.server, flatland_server::ServerConfig::default());
}

#[test]
fn the_units_name_files_that_exist() {
    let names: Vec<String> = files("json5")
        .into_iter()
        .chain(files("toml"))
        .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
        .collect();
    for unit in files("service") {
        let text = std::fs::read_to_string(&unit).unwrap();
        let exec = text
            .lines()
            .find(|l| l.starts_with("ExecStart="))
            .unwrap_or_else(|| panic!("{}: no ExecStart", unit.display()));
        for arg in exec
            .split_whitespace()
            .filter(|a| a.starts_with("/etc/flatland/"))
        {
            let base = arg.rsplit('/').next().unwrap();
            assert!(
                names.iter().any(|n| n == base),
                "{}: {arg} is not in deploy/",
                unit.display()
            );
        }
    }
}

#[test]
fn make_users_writes_a_private_dictionary() {
    let out = std::env::temp_dir().join(format!("flatland-users-{}.txt", std::process::id()));
    let o = std::process::Command::new("sh")
        .arg(deploy().join("make-users.sh"))
        .arg(&out)
        .args(["rig1", "operator"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = std::fs::read_to_string(&out).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), 2);
    assert!(lines[0].starts_with("rig1:") && lines[1].starts_with("operator:"));
    assert_ne!(lines[0][5..], lines[1][9..], "passwords repeat");
    assert!(
        lines
            .iter()
            .all(|l| l.split(':').nth(1).is_some_and(|p| p.len() == 36))
    );
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        let mode = std::fs::metadata(&out).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode, 0o600);
    }
    let _ = std::fs::remove_file(&out);
}
