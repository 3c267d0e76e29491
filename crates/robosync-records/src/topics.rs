//! The topic names of a run, one constant or function per topic: the MCAP recordings (of a
//! simulated run and of a node), the live Foxglove server and the nodes' live feeds all name
//! their channels here, so a layout made for one opens the others.
//!
//! | topic                    | what                                                      |
//! |--------------------------|-----------------------------------------------------------|
//! | `/robots/<id>/pose`      | the robot's pose in frame `world`                         |
//! | `/robots/<id>/reference` | the reference it tracks                                   |
//! | `/robots/<id>/state`     | pose, commands ν ω, ξ, error                              |
//! | `/robots/<id>/link`      | a node's link counters (live feed)                        |
//! | `/robots/<id>/cmd_vel`   | the ROS 2 Twist a node sends its robot (live feed)        |
//! | `/robots/<id>/odom`      | the ROS 2 Odometry a node receives (live feed)            |
//! | `/tf`                    | `world` → `<id>` for every robot                          |
//! | `/link/frames`           | the leader's x through each `chaos` frame                 |
//! | `/link/sent`             | a node's sent frames (its recording)                      |
//! | `/link/received`         | the leader's x as a node decoded it (its recording)       |
//! | `/physics/scene`         | the physics robots' bodies and wheels (`physics.mcap`)    |

/// Every robot's transform from `world`.
pub const TF: &str = "/tf";
/// The leader's x through each `chaos` frame: measured, sent, decoded, decoded with a wrong key.
pub const LINK_FRAMES: &str = "/link/frames";
/// A node's sent frames.
pub const LINK_SENT: &str = "/link/sent";
/// The leader's x as a node decoded it from the frames it accepted.
pub const LINK_RECEIVED: &str = "/link/received";

/// The physics robots' chassis and wheels as a `foxglove.SceneUpdate` ([`crate::scene`]).
pub const PHYSICS_SCENE: &str = "/physics/scene";

const ROBOTS: &str = "/robots/";

fn robot(id: &str, what: &str) -> String {
    format!("{ROBOTS}{id}/{what}")
}

/// `/robots/<id>/pose`.
pub fn robot_pose(id: &str) -> String {
    robot(id, "pose")
}

/// `/robots/<id>/reference`.
pub fn robot_reference(id: &str) -> String {
    robot(id, "reference")
}

/// `/robots/<id>/state`.
pub fn robot_state(id: &str) -> String {
    robot(id, "state")
}

/// `/robots/<id>/link`.
pub fn robot_link(id: &str) -> String {
    robot(id, "link")
}

/// `/robots/<id>/cmd_vel`.
pub fn robot_cmd_vel(id: &str) -> String {
    robot(id, "cmd_vel")
}

/// `/robots/<id>/odom`.
pub fn robot_odom(id: &str) -> String {
    robot(id, "odom")
}

/// The robot id of a `/robots/<id>/state` topic, `None` for any other topic.
pub fn state_robot(topic: &str) -> Option<&str> {
    topic.strip_prefix(ROBOTS)?.strip_suffix("/state")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_robot_topic_names_the_robot_and_the_state_topic_reads_back() {
        assert_eq!(robot_pose("f1"), "/robots/f1/pose");
        assert_eq!(robot_reference("f1"), "/robots/f1/reference");
        assert_eq!(robot_state("f1"), "/robots/f1/state");
        assert_eq!(robot_link("f1"), "/robots/f1/link");
        assert_eq!(robot_cmd_vel("f1"), "/robots/f1/cmd_vel");
        assert_eq!(robot_odom("f1"), "/robots/f1/odom");
        assert_eq!(state_robot(&robot_state("leader")), Some("leader"));
        assert_eq!(state_robot(&robot_pose("leader")), None);
        assert_eq!(state_robot(TF), None);
    }
}
