//! `robosync certs`: a development certificate authority and one certificate per node, for
//! running nodes over mutual TLS (`--tls-ca`, `--tls-cert`, `--tls-key`).

use anyhow::Context;
use clap::Args;
use rcgen::{
    BasicConstraints, CertificateParams, DnType, ExtendedKeyUsagePurpose, IsCa, Issuer, KeyPair,
    KeyUsagePurpose,
};
use robosync_net::security::{fleet_acl, Security, TlsFiles};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// The long help of `robosync certs`.
pub const LONG_ABOUT: &str = "Make a development certificate authority and one certificate per node \
for running nodes over mutual TLS.\n\n\
Writes DIR/ca.pem and DIR/ca.key (the CA), and for each node ID DIR/ID.pem and DIR/ID.key: a \
certificate whose common name is the node id (its subject in the access control of `robosync acl`) \
and whose subject alternative names are the node id itself plus every --san, so that a certificate \
names its own node only. With --loopback every certificate also names localhost, 127.0.0.1 and ::1, \
for nodes on one machine (tls/127.0.0.1:PORT); the name check then proves nothing between them and \
the access control, matched by common name, tells the nodes apart. Private keys are written with \
mode 0600. Nothing is overwritten: if a file exists, nothing is written.\n\n\
Keep ca.key off the robots: a node needs ca.pem, its own ID.pem and its own ID.key only. For \
production use your organisation's CA.\n\n\
Example (one machine):\n  robosync certs --out pki --nodes leader,follower --loopback\n  \
robosync leader --listen tls/127.0.0.1:7447 --tls-ca pki/ca.pem --tls-cert pki/leader.pem --tls-key pki/leader.key\n\
Example (robots on two machines):\n  robosync certs --out pki --nodes leader,follower \
--node-san leader=192.0.2.10 --node-san follower=192.0.2.11";

/// Arguments of `robosync certs`.
#[derive(Args, Debug)]
pub struct CertsArgs {
    /// Folder to write the CA and node certificates into (created if missing).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Node ids, comma-separated (each becomes a certificate's common name).
    #[arg(long, value_name = "ID,...", value_delimiter = ',', required = true)]
    pub nodes: Vec<String>,
    /// Extra subject alternative names for every node certificate (DNS names or IP addresses,
    /// comma-separated), e.g. the robots' addresses.
    #[arg(long, value_name = "NAME,...", value_delimiter = ',')]
    pub san: Vec<String>,
    /// Extra names for one node's certificate only, ID=NAME (repeatable), e.g. the address of
    /// the robot the node runs on: --node-san follower-bridge=192.0.2.11.
    #[arg(long, value_name = "ID=NAME")]
    pub node_san: Vec<String>,
    /// Also name localhost, 127.0.0.1 and ::1 in every node certificate (nodes on one
    /// machine; the access control then tells them apart by common name).
    #[arg(long)]
    pub loopback: bool,
    /// Validity of the certificates, days.
    #[arg(long, default_value_t = 365)]
    pub days: u32,
}

/// The names `--loopback` adds to every node certificate.
pub const LOOPBACK_NAMES: [&str; 3] = ["localhost", "127.0.0.1", "::1"];

/// `sans` with the loopback names in front (for the nodes of one machine).
pub fn with_loopback(sans: &[String]) -> Vec<String> {
    LOOPBACK_NAMES
        .iter()
        .map(|n| n.to_string())
        .chain(sans.iter().cloned())
        .collect()
}

/// `robosync certs`.
pub fn certs(a: CertsArgs) -> anyhow::Result<ExitCode> {
    if let Some(bad) = a.nodes.iter().find(|n| !valid_id(n)) {
        return Err(crate::ui::usage(format!(
            "--nodes: {bad:?} is not a node id; use letters, digits, '-', '_' and '.' only"
        )));
    }
    if a.days == 0 {
        return Err(crate::ui::usage(
            "--days is 0; give the validity in days (at least 1)",
        ));
    }
    let sans = if a.loopback {
        with_loopback(&a.san)
    } else {
        a.san.clone()
    };
    let mut per_node: Vec<(String, String)> = Vec::new();
    for pair in &a.node_san {
        match pair.split_once('=') {
            Some((id, name)) if a.nodes.iter().any(|n| n == id) && !name.is_empty() => {
                per_node.push((id.to_string(), name.to_string()))
            }
            _ => {
                return Err(crate::ui::usage(format!(
                    "--node-san {pair:?}: give ID=NAME with ID one of --nodes ({}), e.g. \
                     --node-san {}=192.0.2.11",
                    a.nodes.join(", "),
                    a.nodes[0]
                )))
            }
        }
    }
    let ca = write_pki_named(&a.out, &a.nodes, &sans, &per_node, a.days)?;
    outln!(
        "wrote {} (CA) and its key {}",
        ca.display(),
        a.out.join("ca.key").display()
    )?;
    for n in &a.nodes {
        outln!(
            "  {n}: {} {}",
            a.out.join(format!("{n}.pem")).display(),
            a.out.join(format!("{n}.key")).display()
        )?;
    }
    Ok(ExitCode::SUCCESS)
}

fn valid_id(s: &str) -> bool {
    !s.is_empty()
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.'))
}

/// Writes a CA (`dir/ca.pem`, `dir/ca.key`) and a certificate and key for every node
/// (`dir/ID.pem`, `dir/ID.key`), each naming its node id and `sans`; keys get mode 0600. Refuses, before writing anything, if
/// any of those files exists. Returns the CA certificate's path.
pub fn write_pki(
    dir: &Path,
    nodes: &[String],
    sans: &[String],
    days: u32,
) -> anyhow::Result<PathBuf> {
    write_pki_named(dir, nodes, sans, &[], days)
}

/// [`write_pki`] with extra names for single nodes, `(id, name)`.
pub fn write_pki_named(
    dir: &Path,
    nodes: &[String],
    sans: &[String],
    node_sans: &[(String, String)],
    days: u32,
) -> anyhow::Result<PathBuf> {
    let mut targets = vec![dir.join("ca.pem"), dir.join("ca.key")];
    for n in nodes {
        anyhow::ensure!(
            valid_id(n),
            "node id {n:?}: use letters, digits, '-', '_' and '.' only"
        );
        targets.push(dir.join(format!("{n}.pem")));
        targets.push(dir.join(format!("{n}.key")));
    }
    if let Some(existing) = targets.iter().find(|p| p.exists()) {
        anyhow::bail!(
            "{} exists; refusing to overwrite certificates or keys (choose another --out or remove the old files)",
            existing.display()
        );
    }
    CertificateParams::new(sans.to_vec())
        .with_context(|| format!("--san {sans:?}: not DNS names or IP addresses"))?;
    for (id, name) in node_sans {
        CertificateParams::new(vec![name.clone()])
            .with_context(|| format!("--node-san {id}={name}: not a DNS name or IP address"))?;
    }
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let now = time::OffsetDateTime::now_utc();
    let not_before = now - time::Duration::hours(1);
    let not_after = now + time::Duration::days(i64::from(days));

    let ca_key = KeyPair::generate().context("generating the CA key")?;
    let mut ca = CertificateParams::new(Vec::<String>::new())?;
    ca.distinguished_name
        .push(DnType::CommonName, "robosync development CA");
    ca.is_ca = IsCa::Ca(BasicConstraints::Constrained(0));
    ca.key_usages = vec![KeyUsagePurpose::KeyCertSign, KeyUsagePurpose::CrlSign];
    ca.not_before = not_before;
    ca.not_after = not_after;
    let ca_cert = ca
        .self_signed(&ca_key)
        .context("signing the CA certificate")?;
    write_new(&dir.join("ca.pem"), ca_cert.pem().as_bytes(), false)?;
    write_new(&dir.join("ca.key"), ca_key.serialize_pem().as_bytes(), true)?;
    let issuer = Issuer::new(ca, ca_key);

    for n in nodes {
        // The node's own name first: a certificate names its node only (plus what the user
        // asked for).
        let mut names = vec![n.clone()];
        names.extend(sans.iter().filter(|s| *s != n).cloned());
        names.extend(
            node_sans
                .iter()
                .filter(|(id, _)| id == n)
                .map(|(_, name)| name.clone()),
        );
        let mut p = CertificateParams::new(names)?;
        p.distinguished_name.push(DnType::CommonName, n.as_str());
        p.is_ca = IsCa::ExplicitNoCa;
        p.key_usages = vec![
            KeyUsagePurpose::DigitalSignature,
            KeyUsagePurpose::KeyEncipherment,
        ];
        p.extended_key_usages = vec![
            ExtendedKeyUsagePurpose::ServerAuth,
            ExtendedKeyUsagePurpose::ClientAuth,
        ];
        p.not_before = not_before;
        p.not_after = not_after;
        let key = KeyPair::generate().with_context(|| format!("generating the key of {n}"))?;
        let cert = p
            .signed_by(&key, &issuer)
            .with_context(|| format!("signing the certificate of {n}"))?;
        write_new(&dir.join(format!("{n}.pem")), cert.pem().as_bytes(), false)?;
        write_new(
            &dir.join(format!("{n}.key")),
            key.serialize_pem().as_bytes(),
            true,
        )?;
    }
    Ok(dir.join("ca.pem"))
}

/// Creates `path` (never overwriting), mode 0600 for a private key.
fn write_new(path: &Path, bytes: &[u8], private: bool) -> anyhow::Result<()> {
    use std::os::unix::fs::OpenOptionsExt;
    let mut f = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .mode(if private { 0o600 } else { 0o644 })
        .open(path)
        .with_context(|| format!("creating {}", path.display()))?;
    f.write_all(bytes)
        .with_context(|| format!("writing {}", path.display()))?;
    f.sync_all()
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}

/// `--tls-ca`, `--tls-cert`, `--tls-key`: mutual TLS for a command that opens Zenoh.
#[derive(Args, Debug, Clone, Default)]
pub struct TlsArgs {
    /// Certificate authority (PEM) that signed every node's certificate; with --tls-cert and
    /// --tls-key, the session runs over mutual TLS only (endpoints tls/HOST:PORT). Make a
    /// development CA with `robosync certs`.
    #[arg(long, value_name = "FILE", requires_all = ["tls_cert", "tls_key"])]
    pub tls_ca: Option<PathBuf>,
    /// This node's certificate (PEM); its common name is its access-control subject.
    #[arg(long, value_name = "FILE", requires_all = ["tls_ca", "tls_key"])]
    pub tls_cert: Option<PathBuf>,
    /// This node's private key (PEM).
    #[arg(long, value_name = "FILE", requires_all = ["tls_ca", "tls_cert"])]
    pub tls_key: Option<PathBuf>,
}

impl TlsArgs {
    /// The certificate files, when TLS is on.
    pub fn files(&self) -> Option<TlsFiles> {
        match (&self.tls_ca, &self.tls_cert, &self.tls_key) {
            (Some(ca), Some(cert), Some(key)) => Some(TlsFiles {
                ca: ca.clone(),
                cert: cert.clone(),
                key: key.clone(),
            }),
            _ => None,
        }
    }

    /// The session's security with TLS only (no access control), `None` without TLS.
    pub fn security(&self) -> Option<Security> {
        self.files().map(|tls| Security {
            tls: Some(tls),
            access_control: None,
        })
    }
}

/// The default endpoint `tcp/…` as `tls/…` when TLS is on.
pub fn endpoint_for(tls: bool, tcp_endpoint: &str) -> String {
    match (tls, tcp_endpoint.strip_prefix("tcp/")) {
        (true, Some(rest)) => format!("tls/{rest}"),
        _ => tcp_endpoint.to_string(),
    }
}

/// The long help of `robosync acl`.
pub const ACL_ABOUT: &str = "Print the Zenoh access-control configuration (JSON5) of a fleet.\n\n\
Default deny; one subject per robot, matched by the common name of its TLS certificate (the robot id, \
as `robosync certs` makes them). Each robot may put only on its own keys: robosync/FLEET/ID/state/X for \
the robots X that listen to it in the scenario's coupling graph, robosync/FLEET/ID/hs/X for its graph \
neighbours, and in ROS 2 mode a follower on its robot's cmd_vel; it may subscribe to, and is sent, only \
what it receives. In ROS 2 mode each robot's bridge is a subject too (CN ID-bridge): it may put the \
robot's odometry/filtered and subscribe to its cmd_vel.\n\n\
Nodes started with TLS apply the same rules themselves (unless --no-acl); `robosync ros2 fake-robot \
--acl FILE` takes this output; otherwise this command is for a zenohd router or a \
zenoh-bridge-ros2dds configuration, and for review.\n\n\
Example:\n  robosync acl scenarios/paper.toml --fleet lab > acl.json5";

/// Arguments of `robosync acl`.
#[derive(Args, Debug)]
pub struct AclArgs {
    #[command(flatten)]
    pub scenario: crate::run::ScenarioArgs,
    /// Fleet name, the second chunk of the key expressions (default: the scenario name).
    #[arg(long)]
    pub fleet: Option<String>,
}

/// `robosync acl`: prints `{ access_control: { ... } }`.
pub fn acl(a: AclArgs) -> anyhow::Result<ExitCode> {
    let scenario = a.scenario.load()?;
    let fleet = a.fleet.unwrap_or_else(|| scenario.name.clone());
    match fleet_acl(&scenario, &fleet) {
        Ok(acl) => {
            let doc = serde_json::json!({ "access_control": acl });
            outln!("{}", serde_json::to_string_pretty(&doc)?)?;
            Ok(ExitCode::SUCCESS)
        }
        Err(e) => Err(crate::ui::usage(format!("{e}"))),
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)] // a test fails loudly on the first surprise
mod tests {
    use super::*;

    #[test]
    fn writes_a_ca_and_node_files_with_private_keys_0600_and_refuses_to_overwrite() {
        use std::os::unix::fs::PermissionsExt;
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("pki");
        let nodes = vec!["leader".to_string(), "follower".to_string()];
        write_pki(&out, &nodes, &["10.99.0.1".into()], 30).unwrap();
        for f in ["ca.pem", "leader.pem", "follower.pem"] {
            let text = std::fs::read_to_string(out.join(f)).unwrap();
            assert!(text.starts_with("-----BEGIN CERTIFICATE-----"), "{f}");
        }
        for f in ["ca.key", "leader.key", "follower.key"] {
            let mode = std::fs::metadata(out.join(f)).unwrap().permissions().mode();
            assert_eq!(mode & 0o777, 0o600, "{f}");
            assert!(std::fs::read_to_string(out.join(f))
                .unwrap()
                .contains("PRIVATE KEY"));
        }
        let before = std::fs::read(out.join("leader.key")).unwrap();
        let e = write_pki(&out, &nodes, &[], 30).unwrap_err();
        assert!(e.to_string().contains("refusing to overwrite"), "{e}");
        assert_eq!(std::fs::read(out.join("leader.key")).unwrap(), before);
        // A new node next to the old ones is refused too: the CA files exist.
        assert!(write_pki(&out, &["follower2".into()], &[], 30).is_err());
    }

    /// The DNS names and IP addresses a PEM certificate names (its subject alternative names).
    fn names_of(pem: &str) -> Vec<String> {
        use x509_parser::extensions::GeneralName;
        let (_, pem) = x509_parser::pem::parse_x509_pem(pem.as_bytes()).unwrap();
        let cert = pem.parse_x509().unwrap();
        let san = cert.subject_alternative_name().unwrap().unwrap();
        san.value
            .general_names
            .iter()
            .map(|n| match n {
                GeneralName::DNSName(d) => d.to_string(),
                GeneralName::IPAddress(b) => match b.len() {
                    4 => std::net::Ipv4Addr::from(<[u8; 4]>::try_from(*b).unwrap()).to_string(),
                    _ => std::net::Ipv6Addr::from(<[u8; 16]>::try_from(*b).unwrap()).to_string(),
                },
                other => format!("{other:?}"),
            })
            .collect()
    }

    #[test]
    fn a_node_certificate_names_its_node_only_unless_loopback_is_asked_for() {
        let dir = tempfile::tempdir().unwrap();
        let nodes = vec!["leader".to_string(), "follower".to_string()];
        write_pki(&dir.path().join("a"), &nodes, &[], 30).unwrap();
        let read = |d: &str, f: &str| std::fs::read_to_string(dir.path().join(d).join(f)).unwrap();
        assert_eq!(names_of(&read("a", "leader.pem")), ["leader"]);
        assert_eq!(names_of(&read("a", "follower.pem")), ["follower"]);
        let sans = with_loopback(&["192.0.2.7".into()]);
        write_pki(&dir.path().join("b"), &nodes, &sans, 30).unwrap();
        assert_eq!(
            names_of(&read("b", "follower.pem")),
            ["follower", "localhost", "127.0.0.1", "::1", "192.0.2.7"]
        );
        let one = [("follower".to_string(), "192.0.2.11".to_string())];
        write_pki_named(&dir.path().join("c"), &nodes, &[], &one, 30).unwrap();
        assert_eq!(names_of(&read("c", "leader.pem")), ["leader"]);
        assert_eq!(
            names_of(&read("c", "follower.pem")),
            ["follower", "192.0.2.11"]
        );
    }

    #[test]
    fn a_bad_node_id_is_refused_before_anything_is_written() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("pki");
        assert!(write_pki(&out, &["a/b".into()], &[], 30).is_err());
        assert!(!out.exists());
    }
}
