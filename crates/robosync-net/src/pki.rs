//! A development public-key infrastructure for mutual TLS: a certificate authority and one
//! certificate per node, written as PEM files (what `robosync certs` and `robosync fleet
//! --tls` make).
//!
//! Every node certificate's common name is its node id (its subject in the access control of
//! [`crate::security::fleet_acl`]); its subject alternative names are the node id itself and
//! the names the caller adds, so a certificate names its own node only. [`with_loopback`]
//! adds `localhost`, `127.0.0.1` and `::1` for nodes on one machine, where the name check
//! then proves nothing and the access control, matched by common name, tells the nodes apart.
//!
//! Files are created, never overwritten (all targets are checked before the first is
//! written), private keys with mode 0600, each synced to disk.

use rcgen::{
    BasicConstraints, CertificateParams, DnType, ExtendedKeyUsagePurpose, IsCa, Issuer, KeyPair,
    KeyUsagePurpose,
};
use std::io::Write;
use std::path::{Path, PathBuf};

/// The names [`with_loopback`] adds to every node certificate.
pub const LOOPBACK_NAMES: [&str; 3] = ["localhost", "127.0.0.1", "::1"];

/// Why a set of certificates could not be made.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PkiError {
    /// A node id that cannot be a certificate's name and a file name.
    #[error("node id {0:?}: use letters, digits, '-', '_' and '.' only")]
    BadId(String),
    /// A file of the set exists already.
    #[error("{} exists; refusing to overwrite certificates or keys (choose another folder or remove the old files)", .0.display())]
    Exists(PathBuf),
    /// An extra name is neither a DNS name nor an IP address.
    #[error("{what} {name:?}: not a DNS name or IP address")]
    BadName {
        /// Which option gave it (`--san`, `--node-san ID=…`).
        what: String,
        /// The name.
        name: String,
    },
    /// Zero days of validity.
    #[error("a validity of 0 days; give at least 1")]
    NoValidity,
    /// Key generation or signing failed.
    #[error("{what}: {source}")]
    Crypto {
        /// What was being made.
        what: String,
        /// Why it failed.
        #[source]
        source: rcgen::Error,
    },
    /// A file could not be created or written.
    #[error("{}: {source}", .path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
}

/// Whether `s` may be a node id of a certificate: letters, digits, `-`, `_`, `.`.
pub fn valid_node_id(s: &str) -> bool {
    !s.is_empty()
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.'))
}

/// `sans` with the loopback names in front (for the nodes of one machine).
pub fn with_loopback(sans: &[String]) -> Vec<String> {
    LOOPBACK_NAMES
        .iter()
        .map(|n| n.to_string())
        .chain(sans.iter().cloned())
        .collect()
}

/// Writes a CA (`dir/ca.pem`, `dir/ca.key`) and a certificate and key for every node
/// (`dir/ID.pem`, `dir/ID.key`), each naming its node id and `sans`; keys get mode 0600.
/// Refuses, before writing anything, if any of those files exists. Returns the CA
/// certificate's path.
pub fn write_pki(
    dir: &Path,
    nodes: &[String],
    sans: &[String],
    days: u32,
) -> Result<PathBuf, PkiError> {
    write_pki_named(dir, nodes, sans, &[], days)
}

/// [`write_pki`] with extra names for single nodes, `(id, name)`.
pub fn write_pki_named(
    dir: &Path,
    nodes: &[String],
    sans: &[String],
    node_sans: &[(String, String)],
    days: u32,
) -> Result<PathBuf, PkiError> {
    if days == 0 {
        return Err(PkiError::NoValidity);
    }
    let mut targets = vec![dir.join("ca.pem"), dir.join("ca.key")];
    for n in nodes {
        if !valid_node_id(n) {
            return Err(PkiError::BadId(n.clone()));
        }
        targets.push(dir.join(format!("{n}.pem")));
        targets.push(dir.join(format!("{n}.key")));
    }
    if let Some(existing) = targets.iter().find(|p| p.exists()) {
        return Err(PkiError::Exists(existing.clone()));
    }
    let bad_name = |what: &str, name: &str| PkiError::BadName {
        what: what.to_string(),
        name: name.to_string(),
    };
    if let Some(s) = sans
        .iter()
        .find(|s| CertificateParams::new(vec![(*s).clone()]).is_err())
    {
        return Err(bad_name("--san", s));
    }
    for (id, name) in node_sans {
        CertificateParams::new(vec![name.clone()])
            .map_err(|_| bad_name(&format!("--node-san {id}="), name))?;
    }
    std::fs::create_dir_all(dir).map_err(|source| PkiError::Io {
        path: dir.to_path_buf(),
        source,
    })?;
    let now = time::OffsetDateTime::now_utc();
    let not_before = now - time::Duration::hours(1);
    let not_after = now + time::Duration::days(i64::from(days));
    let crypto = |what: &str| {
        let what = what.to_string();
        move |source| PkiError::Crypto { what, source }
    };

    let ca_key = KeyPair::generate().map_err(crypto("generating the CA key"))?;
    let mut ca = CertificateParams::new(Vec::<String>::new()).map_err(crypto("the CA"))?;
    ca.distinguished_name
        .push(DnType::CommonName, "robosync development CA");
    ca.is_ca = IsCa::Ca(BasicConstraints::Constrained(0));
    ca.key_usages = vec![KeyUsagePurpose::KeyCertSign, KeyUsagePurpose::CrlSign];
    ca.not_before = not_before;
    ca.not_after = not_after;
    let ca_cert = ca
        .self_signed(&ca_key)
        .map_err(crypto("signing the CA certificate"))?;
    write_new(&dir.join("ca.pem"), ca_cert.pem().as_bytes(), false)?;
    write_new(&dir.join("ca.key"), ca_key.serialize_pem().as_bytes(), true)?;
    let issuer = Issuer::new(ca, ca_key);

    for n in nodes {
        // The node's own name first: a certificate names its node only (plus what the
        // caller asked for).
        let mut names = vec![n.clone()];
        names.extend(sans.iter().filter(|s| *s != n).cloned());
        names.extend(
            node_sans
                .iter()
                .filter(|(id, _)| id == n)
                .map(|(_, name)| name.clone()),
        );
        let mut p = CertificateParams::new(names).map_err(crypto(n))?;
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
        let key = KeyPair::generate().map_err(crypto(&format!("generating the key of {n}")))?;
        let cert = p
            .signed_by(&key, &issuer)
            .map_err(crypto(&format!("signing the certificate of {n}")))?;
        write_new(&dir.join(format!("{n}.pem")), cert.pem().as_bytes(), false)?;
        write_new(
            &dir.join(format!("{n}.key")),
            key.serialize_pem().as_bytes(),
            true,
        )?;
    }
    Ok(dir.join("ca.pem"))
}

/// Creates `path` (never overwriting), mode 0600 for a private key, synced to disk.
fn write_new(path: &Path, bytes: &[u8], private: bool) -> Result<(), PkiError> {
    use std::os::unix::fs::OpenOptionsExt;
    let io = |source| PkiError::Io {
        path: path.to_path_buf(),
        source,
    };
    let mut f = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .mode(if private { 0o600 } else { 0o644 })
        .open(path)
        .map_err(io)?;
    f.write_all(bytes).map_err(io)?;
    f.sync_all().map_err(io)
}

/// The files [`write_pki`] wrote for node `id` in `dir`, as a node's TLS files.
pub fn node_files(dir: &Path, id: &str) -> crate::security::TlsFiles {
    crate::security::TlsFiles {
        ca: dir.join("ca.pem"),
        cert: dir.join(format!("{id}.pem")),
        key: dir.join(format!("{id}.key")),
    }
}
