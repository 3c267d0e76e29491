//! ROS names and the key expressions of `zenoh-bridge-ros2dds`.
//!
//! The bridge routes a ROS topic to the Zenoh key expression made of its name without the
//! leading `/`: `/cmd_vel` → `cmd_vel`, `/bot1/cmd_vel` → `bot1/cmd_vel`. A bridge started
//! with a namespace (`zenoh-bridge-ros2dds -n /bot1`) prefixes it: the robot's `/cmd_vel`
//! then travels on `bot1/cmd_vel`. Either way a Zenoh application uses
//! `<namespace>/<topic>`, which is what [`topic_key`] builds.

/// Why a namespace or topic name is not a valid ROS name.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum NameError {
    /// A token is empty, starts with a digit, or has a character ROS names do not allow.
    #[error("{what} {value:?} is not a ROS name: use tokens of letters, digits and '_' (not starting with a digit) separated by single '/', e.g. /rosbot1")]
    Invalid {
        /// Which name.
        what: &'static str,
        /// The value.
        value: String,
    },
}

fn tokens<'a>(what: &'static str, name: &'a str) -> Result<Vec<&'a str>, NameError> {
    let trimmed = name.strip_prefix('/').unwrap_or(name);
    let trimmed = trimmed.strip_suffix('/').unwrap_or(trimmed);
    if trimmed.is_empty() {
        return Ok(Vec::new());
    }
    let toks: Vec<&str> = trimmed.split('/').collect();
    let ok = toks.iter().all(|t| {
        t.chars()
            .next()
            .is_some_and(|c| c.is_ascii_alphabetic() || c == '_')
            && t.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
    });
    if ok {
        Ok(toks)
    } else {
        Err(NameError::Invalid {
            what,
            value: name.into(),
        })
    }
}

/// Checks a namespace (`""`, `/`, `/bot1`, `bot1`, `/fleet/bot1`).
pub fn check_namespace(namespace: &str) -> Result<(), NameError> {
    tokens("namespace", namespace).map(|_| ())
}

/// The key expression of topic `topic` (relative, e.g. `cmd_vel` or `odometry/filtered`)
/// under `namespace`: `topic_key("/bot1", "cmd_vel") == "bot1/cmd_vel"`.
pub fn topic_key(namespace: &str, topic: &str) -> Result<String, NameError> {
    let mut all = tokens("namespace", namespace)?;
    let t = tokens("topic", topic)?;
    if t.is_empty() {
        return Err(NameError::Invalid {
            what: "topic",
            value: topic.into(),
        });
    }
    all.extend(t);
    Ok(all.join("/"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_are_the_ros_names_without_the_leading_slash() {
        assert_eq!(topic_key("", "cmd_vel").unwrap(), "cmd_vel");
        assert_eq!(topic_key("/", "cmd_vel").unwrap(), "cmd_vel");
        assert_eq!(topic_key("/bot1", "cmd_vel").unwrap(), "bot1/cmd_vel");
        assert_eq!(topic_key("bot1/", "/cmd_vel").unwrap(), "bot1/cmd_vel");
        assert_eq!(
            topic_key("/fleet/rosbot_2", "odometry/filtered").unwrap(),
            "fleet/rosbot_2/odometry/filtered"
        );
    }

    #[test]
    fn bad_names_are_refused() {
        for ns in ["//a", "/1bot", "/bot-1", "a b", "/a//b", "*", "a/**"] {
            assert!(topic_key(ns, "cmd_vel").is_err(), "{ns}");
        }
        assert!(topic_key("/bot1", "").is_err());
    }
}
