//! `robosync certs`: a development certificate authority and one certificate per node, for
//! running nodes over mutual TLS (`--tls-ca`, `--tls-cert`, `--tls-key`).

use clap::Args;
use robosync_net::pki::{valid_node_id, with_loopback, write_pki_named, PkiError};
use robosync_net::security::{fleet_acl, Security, TlsFiles};
use std::path::PathBuf;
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

/// `robosync certs`.
pub fn certs(a: CertsArgs) -> anyhow::Result<ExitCode> {
    if let Some(bad) = a.nodes.iter().find(|n| !valid_node_id(n)) {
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
    let ca = write_pki_named(&a.out, &a.nodes, &sans, &per_node, a.days).map_err(|e| match e {
        // What the user typed or already has on disk: theirs to fix, exit status 2.
        e @ (PkiError::BadId(_)
        | PkiError::Exists(_)
        | PkiError::BadName { .. }
        | PkiError::NoValidity) => crate::ui::usage(e),
        e => e.into(),
    })?;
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
    /// The rules of a fleet that meets at a router (`robosync router`, nodes in client mode):
    /// the same subjects, and the router (CN `router`) may put and be sent the fleet's keys.
    #[arg(long)]
    pub router: bool,
}

/// `robosync acl`: prints `{ access_control: { ... } }`.
pub fn acl(a: AclArgs) -> anyhow::Result<ExitCode> {
    let scenario = a.scenario.load()?;
    let fleet = a.fleet.unwrap_or_else(|| scenario.name.clone());
    let acl = match a.router {
        true => robosync_net::security::fleet_acl_via_router(&scenario, &fleet),
        false => fleet_acl(&scenario, &fleet),
    };
    match acl {
        Ok(acl) => {
            let doc = serde_json::json!({ "access_control": acl });
            outln!("{}", serde_json::to_string_pretty(&doc)?)?;
            Ok(ExitCode::SUCCESS)
        }
        Err(e) => Err(crate::ui::usage(format!("{e}"))),
    }
}
