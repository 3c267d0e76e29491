//! The development PKI: a CA and node certificates that name their node only, private keys
//! 0600, nothing overwritten, a bad id refused before anything is written.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails loudly on the first surprise

use robosync_net::pki::{with_loopback, write_pki, write_pki_named, PkiError};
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
    assert!(matches!(e, PkiError::Exists(_)), "{e}");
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
