//! Keys that are nobody's: low-order X25519 points refused in the roster, in public key
//! files and in handshakes; key and roster files refused when a directory above them lets
//! others swap them.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails loudly on the first surprise

use std::os::unix::fs::PermissionsExt;
use std::path::Path;

use robosync_link::handshake::{
    run_in_memory, HandshakeError, Initiator, InitiatorStep, LinkIdentity, Responder, ResponderStep,
};
use robosync_link::identity::{
    directory_verdict, generate_identity, identity_paths, load_identity, load_public_key,
    load_roster, IdentityError, PublicKey, Roster, StaticKeypair, PUBLIC_KEY_TAG,
};
use robosync_link::{generate_key_file, load_key_file, FleetTag, KeyFileError, NodeId};

/// libsodium's `has_small_order` list: 0, 1, the two points of order 8, p − 1, p, p + 1.
fn libsodium_low_order() -> Vec<[u8; 32]> {
    let mut ff = [0xff; 32];
    ff[31] = 0x7f;
    let near_p = |low: u8| {
        let mut b = ff;
        b[0] = low;
        b
    };
    let mut one = [0u8; 32];
    one[0] = 1;
    vec![
        [0; 32],
        one,
        [
            0xe0, 0xeb, 0x7a, 0x7c, 0x3b, 0x41, 0xb8, 0xae, 0x16, 0x56, 0xe3, 0xfa, 0xf1, 0x9f,
            0xc4, 0x6a, 0xda, 0x09, 0x8d, 0xeb, 0x9c, 0x32, 0xb1, 0xfd, 0x86, 0x62, 0x05, 0x16,
            0x5f, 0x49, 0xb8, 0x00,
        ],
        [
            0x5f, 0x9c, 0x95, 0xbc, 0xa3, 0x50, 0x8c, 0x24, 0xb1, 0xd0, 0xb1, 0x55, 0x9c, 0x83,
            0xef, 0x5b, 0x04, 0x44, 0x5c, 0xc4, 0x58, 0x1c, 0x8e, 0x86, 0xd8, 0x22, 0x4e, 0xdd,
            0xd0, 0x9f, 0x11, 0x57,
        ],
        near_p(0xec),
        near_p(0xed),
        near_p(0xee),
    ]
}

/// Every low-order key in both encodings (bit 255 clear and set: X25519 ignores it).
fn low_order_keys() -> Vec<PublicKey> {
    libsodium_low_order()
        .into_iter()
        .flat_map(|b| {
            let mut high = b;
            high[31] |= 0x80;
            [PublicKey(b), PublicKey(high)]
        })
        .collect()
}

#[test]
fn the_low_order_points_are_exactly_libsodium_s_and_real_keys_are_not() {
    for k in low_order_keys() {
        assert!(k.is_low_order(), "{k}");
    }
    // RFC 7748 §6.1's two public keys, and fresh ones.
    for hex in [
        "8520f0098930a754748b7ddcb43ef75a0dbf3a0d26381af4eba4a98eaa9b4e6a",
        "de9edb7d7b7dc1b4d35b61c2ece435373f8343c85b78674dadfc7e146f882b4f",
    ] {
        assert!(!PublicKey::from_hex(hex).unwrap().is_low_order(), "{hex}");
    }
    for _ in 0..64 {
        assert!(!StaticKeypair::generate().unwrap().public().is_low_order());
    }
    // Neighbours of the low-order encodings are ordinary points.
    for k in low_order_keys() {
        let mut b = k.0;
        b[5] ^= 0x10;
        assert!(!PublicKey(b).is_low_order(), "{}", PublicKey(b));
    }
}

#[test]
fn a_roster_with_a_low_order_key_is_refused_naming_the_robot_and_the_fix() {
    let p = Path::new("roster.toml");
    let good = StaticKeypair::generate().unwrap().public();
    for k in low_order_keys() {
        let text = format!("fleet = \"x\"\n[robots]\nleader = \"{good}\"\nf1 = \"{k}\"\n");
        let e = Roster::from_toml(&text, p).unwrap_err().to_string();
        assert!(e.contains("`robots.f1`"), "{e}");
        assert!(e.contains("low-order"), "{e}");
        assert!(e.contains("robosync keygen --node f1"), "{e}");
    }
    // A roster built in code: `key_of` refuses the key too.
    let roster = Roster {
        fleet: "x".into(),
        robots: [
            ("leader".to_string(), good),
            ("f1".to_string(), PublicKey([0; 32])),
        ]
        .into(),
    };
    assert_eq!(roster.key_of("leader").unwrap(), good);
    let e = roster.key_of("f1").unwrap_err();
    assert!(matches!(e, IdentityError::LowOrderKey { .. }), "{e}");
    assert!(e.to_string().contains("robosync keygen --node f1"), "{e}");
}

#[test]
fn a_public_key_file_with_a_low_order_key_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("f1.pub");
    std::fs::write(&path, format!("{PUBLIC_KEY_TAG} {}\n", "00".repeat(32))).unwrap();
    std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o644)).unwrap();
    let e = load_public_key(&path).unwrap_err();
    assert!(e.to_string().contains("low-order"), "{e}");
}

fn identity(local: &StaticKeypair, remote: PublicKey) -> LinkIdentity {
    LinkIdentity {
        fleet: FleetTag::from_name("paper"),
        local: local.clone(),
        remote,
        psk: None,
    }
}

#[test]
fn a_handshake_with_a_low_order_static_key_fails_on_both_ends() {
    let leader = StaticKeypair::generate().unwrap();
    let follower = StaticKeypair::generate().unwrap();
    for bad in low_order_keys() {
        // The follower's roster names a low-order key for the leader.
        let mut init = Initiator::new(identity(&follower, bad), NodeId(1), NodeId(0));
        let mut resp = Responder::new(identity(&leader, follower.public()), NodeId(0), NodeId(1));
        assert_eq!(
            run_in_memory(&mut init, &mut resp, 0).unwrap_err(),
            HandshakeError::LowOrderKey(bad)
        );
        // The leader's roster names a low-order key for the follower.
        let mut init = Initiator::new(identity(&follower, leader.public()), NodeId(1), NodeId(0));
        let mut resp = Responder::new(identity(&leader, bad), NodeId(0), NodeId(1));
        let e = run_in_memory(&mut init, &mut resp, 0).unwrap_err();
        assert_eq!(e, HandshakeError::LowOrderKey(bad));
        assert!(e.to_string().contains("robosync keygen"), "{e}");
    }
}

#[test]
fn a_low_order_ephemeral_fails_the_handshake() {
    let leader = StaticKeypair::generate().unwrap();
    let follower = StaticKeypair::generate().unwrap();
    for bad in low_order_keys() {
        let mut init = Initiator::new(identity(&follower, leader.public()), NodeId(1), NodeId(0));
        let mut resp = Responder::new(identity(&leader, follower.public()), NodeId(0), NodeId(1));
        let hello = init.poll(0).unwrap().unwrap();
        let ResponderStep::Send(challenge) = resp.on_message(&hello, 0).unwrap() else {
            panic!()
        };
        let InitiatorStep::Send(msg1) = init.on_message(&challenge, 0).unwrap() else {
            panic!()
        };
        // Message 1 with the initiator's ephemeral replaced: refused, opaquely.
        let mut m = msg1.clone();
        m.body[..32].copy_from_slice(&bad.0);
        assert_eq!(
            resp.on_message(&m, 0).unwrap_err(),
            HandshakeError::Authentication
        );
        let ResponderStep::Send(msg2) = resp.on_message(&msg1, 0).unwrap() else {
            panic!()
        };
        // Message 2 with the responder's ephemeral replaced: refused, and the real one
        // still completes the handshake.
        let mut m = msg2.clone();
        m.body[..32].copy_from_slice(&bad.0);
        assert_eq!(
            init.on_message(&m, 0).unwrap_err(),
            HandshakeError::Authentication
        );
        assert!(matches!(
            init.on_message(&msg2, 0).unwrap(),
            InitiatorStep::Established { .. }
        ));
    }
}

#[test]
fn the_directory_rule_is_openssh_s_with_the_sticky_root_exception() {
    let d = Path::new("/srv/keys");
    let me = 1000;
    assert!(directory_verdict(d, me, 0o40755, me).is_ok());
    assert!(directory_verdict(d, 0, 0o40755, me).is_ok());
    assert!(directory_verdict(d, me, 0o40700, me).is_ok());
    // /tmp: root-owned, world-writable, sticky.
    assert!(directory_verdict(d, 0, 0o41777, me).is_ok());
    for (owner, mode) in [(me, 0o40775), (me, 0o40757), (me, 0o41777), (0, 0o40777)] {
        let (reason, fix) = directory_verdict(d, owner, mode, me).unwrap_err();
        assert!(reason.contains("can write"), "{mode:o}: {reason}");
        assert_eq!(fix, "chmod go-w /srv/keys");
    }
    let (reason, fix) = directory_verdict(d, 1001, 0o40755, me).unwrap_err();
    assert!(reason.contains("uid 1001"), "{reason}");
    assert_eq!(fix, "chown 1000 /srv/keys");
}

#[test]
fn a_key_under_a_group_writable_directory_is_refused_naming_it() {
    let top = tempfile::tempdir().unwrap();
    let keys = top.path().join("fleet").join("keys");
    generate_identity(&keys, "leader").unwrap();
    let (key, public) = identity_paths(&keys, "leader");
    let psk = keys.join("fleet.psk");
    generate_key_file(&psk).unwrap();
    // In a tempdir under /tmp (root-owned, sticky): every check passes.
    load_identity(&key).unwrap();
    load_public_key(&public).unwrap();
    load_key_file(&psk).unwrap();
    // The parent of the key directory becomes group-writable.
    let parent = top.path().join("fleet");
    std::fs::set_permissions(&parent, std::fs::Permissions::from_mode(0o775)).unwrap();
    let real = std::fs::canonicalize(&parent).unwrap();
    for e in [
        load_identity(&key).unwrap_err().to_string(),
        load_public_key(&public).unwrap_err().to_string(),
    ] {
        assert!(e.contains(&format!("chmod go-w {}", real.display())), "{e}");
        assert!(e.contains("0775"), "{e}");
    }
    let e = load_key_file(&psk).unwrap_err();
    assert!(matches!(e, KeyFileError::UnsafeDirectory { .. }), "{e}");
    assert!(e.to_string().contains("chmod go-w"), "{e}");
    // A roster in the key directory, reached through a relative path and a symbolic link
    // to the directory: the real directories are checked.
    std::fs::set_permissions(&parent, std::fs::Permissions::from_mode(0o755)).unwrap();
    let roster = Roster {
        fleet: "paper".into(),
        robots: [("leader".to_string(), load_identity(&key).unwrap().public())].into(),
    };
    let rp = keys.join("roster.toml");
    robosync_link::identity::write_roster(&rp, &roster).unwrap();
    let link = top.path().join("link");
    std::os::unix::fs::symlink(&keys, &link).unwrap();
    assert_eq!(load_roster(&link.join("roster.toml")).unwrap(), roster);
    std::fs::set_permissions(&keys, std::fs::Permissions::from_mode(0o777)).unwrap();
    let e = load_roster(&link.join("roster.toml")).unwrap_err();
    assert!(matches!(e, IdentityError::UnsafeDirectory { .. }), "{e}");
    assert!(
        e.to_string()
            .contains(&std::fs::canonicalize(&keys).unwrap().display().to_string()),
        "{e}"
    );
    // A sticky directory owned by the user (not root) is no exception.
    std::fs::set_permissions(&keys, std::fs::Permissions::from_mode(0o1777)).unwrap();
    let mine = std::os::unix::fs::MetadataExt::uid(&std::fs::metadata(&keys).unwrap()) != 0;
    assert_eq!(load_roster(&rp).is_err(), mine);
}
