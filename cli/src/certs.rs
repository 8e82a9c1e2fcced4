//! `flatland certs`: a certificate authority and node certificates for
//! zenoh's mutual TLS (deploy/README.md, "Security").
//!
//! Every node gets one certificate, used both to listen and to connect (a
//! router accepts links and opens them to other routers). Its common name
//! is the node's name, which is what the routers' access control matches
//! (`cert_common_names`); its subject alternative names are the names and
//! addresses others dial it by, which zenoh checks on connect
//! (`verify_name_on_connect`). A directory that already holds `ca.pem` and
//! `ca.key` (made by this command) keeps its CA, so nodes can be added
//! later; `--new-ca` replaces
//! it (and with it every certificate it signed).
//!
//! These are certificates for a lab network run by its owners. For
//! anything facing the internet use your organisation's PKI.

use std::fs;
use std::path::{Path, PathBuf};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use clap::Args;
use rcgen::{
    BasicConstraints, CertificateParams, DistinguishedName, DnType, ExtendedKeyUsagePurpose, IsCa,
    Issuer, KeyPair, KeyUsagePurpose,
};

use crate::Failure;

/// Make a CA (or reuse the one in `--out`) and a certificate per node.
#[derive(Debug, Args)]
pub struct CertsArgs {
    /// Directory for ca.pem, ca.key and NAME.pem / NAME.key per node.
    #[arg(long, default_value = "certs")]
    pub out: String,
    /// Nodes: NAME or NAME=SAN,SAN,... (DNS names or IP addresses others
    /// reach it by). NAME becomes the certificate's common name; every
    /// node's SANs include NAME, localhost and 127.0.0.1.
    #[arg(required = true)]
    pub nodes: Vec<String>,
    /// Days the certificates are valid.
    #[arg(long, default_value_t = 365)]
    pub days: u32,
    /// Make a new CA even if `--out` has one.
    #[arg(long)]
    pub new_ca: bool,
}

/// One node to certify.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Node {
    /// Common name and file stem.
    pub name: String,
    /// Subject alternative names.
    pub sans: Vec<String>,
}

/// Parse `NAME` or `NAME=SAN,SAN`.
pub fn parse_node(s: &str) -> Result<Node, String> {
    let (name, extra) = s.split_once('=').unwrap_or((s, ""));
    let ok = |c: char| c.is_ascii_alphanumeric() || c == '-' || c == '_' || c == '.';
    if name.is_empty() || !name.chars().all(ok) {
        return Err(format!(
            "node name {name:?}: use letters, digits, '-', '_' or '.' (it names files and the certificate)"
        ));
    }
    let mut sans = vec![name.to_string(), "localhost".into(), "127.0.0.1".into()];
    for san in extra.split(',').map(str::trim).filter(|x| !x.is_empty()) {
        if !san.chars().all(|c| ok(c) || c == ':' || c == '*') {
            return Err(format!("{name}: SAN {san:?} is not a DNS name or address"));
        }
        if !sans.iter().any(|x| x == san) {
            sans.push(san.to_string());
        }
    }
    Ok(Node {
        name: name.to_string(),
        sans,
    })
}

/// The civil date (year, month, day) of a day count since 1970-01-01
/// (H. Hinnant's algorithm).
fn civil(days: i64) -> (i32, u8, u8) {
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = (doy - (153 * mp + 2) / 5 + 1) as u8;
    let m = if mp < 10 { mp + 3 } else { mp - 9 } as u8;
    let y = (yoe + era * 400 + i64::from(m <= 2)) as i32;
    (y, m, d)
}

fn validity(params: &mut CertificateParams, days: u32) {
    let today = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_secs() / 86_400) as i64;
    // From yesterday, so a clock a little behind does not refuse it.
    let (y, m, d) = civil(today - 1);
    params.not_before = rcgen::date_time_ymd(y, m, d);
    params.not_after = params.not_before + Duration::from_secs(86_400 * (u64::from(days) + 1));
}

fn write(path: &Path, text: &str, secret: bool) -> Result<(), Failure> {
    fs::write(path, text)
        .map_err(|e| Failure::Other(anyhow::anyhow!("{}: {e}", path.display())))?;
    #[cfg(unix)]
    if secret {
        use std::os::unix::fs::PermissionsExt;
        fs::set_permissions(path, fs::Permissions::from_mode(0o600))
            .map_err(|e| Failure::Other(anyhow::anyhow!("{}: {e}", path.display())))?;
    }
    #[cfg(not(unix))]
    let _ = secret;
    Ok(())
}

fn other(what: &str) -> impl Fn(rcgen::Error) -> Failure + '_ {
    move |e| Failure::Other(anyhow::anyhow!("{what}: {e}"))
}

/// The CA's parameters: the same each time, so a CA made here can sign
/// again from its key alone.
fn ca_params(days: u32) -> Result<CertificateParams, Failure> {
    let mut p = CertificateParams::new(Vec::<String>::new()).map_err(other("CA"))?;
    let mut dn = DistinguishedName::new();
    dn.push(DnType::CommonName, "Flatland lab CA");
    dn.push(DnType::OrganizationName, "Flatland");
    p.distinguished_name = dn;
    p.is_ca = IsCa::Ca(BasicConstraints::Constrained(0));
    p.key_usages = vec![
        KeyUsagePurpose::KeyCertSign,
        KeyUsagePurpose::CrlSign,
        KeyUsagePurpose::DigitalSignature,
    ];
    validity(&mut p, days.max(365));
    Ok(p)
}

/// Run `flatland certs`.
pub fn run(a: &CertsArgs) -> Result<(), Failure> {
    let nodes = a
        .nodes
        .iter()
        .map(|s| parse_node(s))
        .collect::<Result<Vec<_>, _>>()
        .map_err(Failure::Input)?;
    if a.days == 0 || a.days > 3650 {
        return Err(Failure::Input("--days must be 1..=3650".into()));
    }
    let out = PathBuf::from(&a.out);
    fs::create_dir_all(&out)
        .map_err(|e| Failure::Other(anyhow::anyhow!("{}: {e}", out.display())))?;
    let (ca_pem, ca_key) = (out.join("ca.pem"), out.join("ca.key"));
    let issuer = if !a.new_ca && ca_pem.exists() && ca_key.exists() {
        // Signing needs the CA's subject, key identifier method and key
        // usages (all fixed by `ca_params`) and its key: the CA certificate
        // itself need not be parsed.
        let text = fs::read_to_string(&ca_key)
            .map_err(|e| Failure::Other(anyhow::anyhow!("{}: {e}", ca_key.display())))?;
        let key = KeyPair::from_pem(&text).map_err(other("ca.key"))?;
        println!("reusing the CA in {}", ca_pem.display());
        Issuer::new(ca_params(a.days)?, key)
    } else {
        let p = ca_params(a.days)?;
        let key = KeyPair::generate().map_err(other("CA key"))?;
        let cert = p.self_signed(&key).map_err(other("CA"))?;
        write(&ca_pem, &cert.pem(), false)?;
        write(&ca_key, &key.serialize_pem(), true)?;
        println!("new CA: {}", ca_pem.display());
        Issuer::new(p, key)
    };
    for n in &nodes {
        let mut p = CertificateParams::new(n.sans.clone()).map_err(other(&n.name))?;
        let mut dn = DistinguishedName::new();
        dn.push(DnType::CommonName, n.name.as_str());
        dn.push(DnType::OrganizationName, "Flatland");
        p.distinguished_name = dn;
        p.is_ca = IsCa::ExplicitNoCa;
        p.key_usages = vec![
            KeyUsagePurpose::DigitalSignature,
            KeyUsagePurpose::KeyEncipherment,
        ];
        p.extended_key_usages = vec![
            ExtendedKeyUsagePurpose::ServerAuth,
            ExtendedKeyUsagePurpose::ClientAuth,
        ];
        validity(&mut p, a.days);
        let key = KeyPair::generate().map_err(other(&n.name))?;
        let cert = p.signed_by(&key, &issuer).map_err(other(&n.name))?;
        let (pem, keyf) = (
            out.join(format!("{}.pem", n.name)),
            out.join(format!("{}.key", n.name)),
        );
        write(&pem, &cert.pem(), false)?;
        write(&keyf, &key.serialize_pem(), true)?;
        println!(
            "{}: {} (CN {}, SANs {})",
            n.name,
            pem.display(),
            n.name,
            n.sans.join(", ")
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn node_names_and_sans_parse() {
        let n = parse_node("rig1=10.0.0.7,rig1.lab").unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(n.name, "rig1");
        assert_eq!(
            n.sans,
            ["rig1", "localhost", "127.0.0.1", "10.0.0.7", "rig1.lab"]
        );
        assert!(parse_node("").is_err());
        assert!(parse_node("../etc").is_err());
        assert!(parse_node("a=b c").is_err());
    }

    #[test]
    fn civil_dates() {
        assert_eq!(civil(0), (1970, 1, 1));
        assert_eq!(civil(20_800), (2026, 12, 13));
        assert_eq!(civil(11_016), (2000, 2, 29));
    }
}
