//! The Zenoh key expressions of a fleet's links: one function per kind of traffic, so the
//! node, the transport security rules and the benches name the same keys. Imports nothing of
//! this crate.
//!
//! Every key starts `robosync/<fleet>/<sender>/`, except the poses of `[safety]`, which start
//! `robosync/<fleet>/cell/` (the sender is their last chunk); no robot id or fleet name holds
//! a `/`.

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

/// The key expression on which `robot` publishes its pose while its point ahead is in cell
/// `(i, j)` of the fleet's pose grid (`[safety]`, docs/net.md):
/// `robosync/<fleet>/cell/<i>/<j>/pose/<robot>`. `robot = "*"` gives the subscription to
/// every pose of the cell, `i = j = "*"` every cell's.
pub fn cell_pose_key(fleet: &str, i: &str, j: &str, robot: &str) -> String {
    format!("robosync/{fleet}/cell/{i}/{j}/pose/{robot}")
}

/// The fleet name the pose frames of fleet `fleet` use in their key derivations and
/// signatures: `<fleet>/pose` (no robot id or fleet name has a `/`, so it names no state link).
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
