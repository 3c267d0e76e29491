//! The Zenoh key expressions of a fleet's links: one function per kind of traffic, so the
//! node, the transport security rules and the benches name the same keys. Imports nothing of
//! this crate.
//!
//! Every key starts `robosync/<fleet>/<sender>/`; no robot id or fleet name holds a `/`.

/// The key expression on which `sender` publishes its frames for `receiver`:
/// `robosync/<fleet>/<sender>/state/<receiver>`.
pub fn state_key(fleet: &str, sender: &str, receiver: &str) -> String {
    format!("robosync/{fleet}/{sender}/state/{receiver}")
}

/// The key expression on which `from` publishes its handshake messages for `to` (session
/// modes): `robosync/<fleet>/<from>/hs/<to>`.
pub fn hs_key(fleet: &str, from: &str, to: &str) -> String {
    format!("robosync/{fleet}/{from}/hs/{to}")
}

/// The key expression on which `sender` publishes its pose for `receiver`:
/// `robosync/<fleet>/<sender>/pose/<receiver>`.
pub fn pose_key(fleet: &str, sender: &str, receiver: &str) -> String {
    format!("robosync/{fleet}/{sender}/pose/{receiver}")
}

/// The key expression of the handshake messages of `from` for `to` on a pose link (session
/// modes): `robosync/<fleet>/<from>/pose-hs-i/<to>` when `from` is the link's initiator (the
/// receiver of the poses), `robosync/<fleet>/<from>/pose-hs-r/<to>` when it is the responder
/// (their sender). Two robots have a pose link each way, so the role is in the key.
pub fn pose_hs_key(fleet: &str, from: &str, to: &str, initiator: bool) -> String {
    let role = if initiator { 'i' } else { 'r' };
    format!("robosync/{fleet}/{from}/pose-hs-{role}/{to}")
}

/// The fleet name the pose links of fleet `fleet` use in their key derivations and handshake
/// prologues: `<fleet>/pose` (no robot id or fleet name has a `/`, so it names no state link).
pub fn pose_domain(fleet: &str) -> String {
    format!("{fleet}/pose")
}

/// The key expression on which node `id` asks the physics process of a lockstep run for its
/// next turn (a `rosgraph_msgs/msg/Clock`: the time it sleeps until):
/// `robosync/<fleet>/<id>/clock/physics` (docs/physics.md).
pub fn sim_request_key(fleet: &str, id: &str) -> String {
    format!("robosync/{fleet}/{id}/clock/physics")
}

/// The key expression on which the physics process grants node `id` its turn (a
/// `rosgraph_msgs/msg/Clock`: the time now): `robosync/<fleet>/physics/clock/<id>`.
pub fn sim_grant_key(fleet: &str, id: &str) -> String {
    format!("robosync/{fleet}/physics/clock/{id}")
}
