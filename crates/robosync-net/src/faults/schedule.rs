//! The fault schedule file of `robosync fleet --faults FILE.toml`: timed faults on named
//! nodes, checked against the scenario before any node starts.
//!
//! ```toml
//! slack_s = 0.3            # scheduling slack over link.timeout_s (default 0.3 s)
//! recovery_s = 1.0         # tracking again within this of a recovery (default 1 s)
//! memory_growth_kib = 8192 # resident-set growth a node may show (default 8 MiB)
//!
//! [[fault]]
//! at_s = 4.0               # simulated time from t = 0
//! node = "leader"
//! action = "kill"          # kill | restart | stop | cont | starve
//!
//! [[fault]]
//! at_s = 6.0
//! node = "leader"
//! action = "restart"
//!
//! [[fault]]
//! at_s = 12.0
//! node = "f5"
//! action = "starve"
//! for_s = 3.0              # starve only: how long
//! cpu_share = 0.2          # starve only: the share of wall time the node may run
//! ```

use robosync_scenario::Scenario;
use serde::Deserialize;

/// What is done to a node.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Action {
    /// SIGKILL: the process dies at once (its flight recording is what it leaves).
    Kill,
    /// A new process of a killed node, with the fleet's origin of time.
    Restart,
    /// SIGSTOP: the process is frozen.
    Stop,
    /// SIGCONT: a frozen process runs again.
    Cont,
    /// CPU starvation for `for_s`: the process is frozen (SIGSTOP) for `1 - cpu_share` of
    /// every [`STARVE_PERIOD_S`] of wall time and runs (SIGCONT) for the rest.
    Starve,
}

impl Action {
    /// The name in a schedule file.
    pub fn name(self) -> &'static str {
        match self {
            Action::Kill => "kill",
            Action::Restart => "restart",
            Action::Stop => "stop",
            Action::Cont => "cont",
            Action::Starve => "starve",
        }
    }
}

/// Wall-clock period of a starvation's freeze-and-run cycle, s.
pub const STARVE_PERIOD_S: f64 = 0.05;

/// One timed fault.
#[derive(Clone, Debug, PartialEq, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct Fault {
    /// Simulated time of the fault, s from t = 0.
    pub at_s: f64,
    /// The robot id of the node.
    pub node: String,
    /// What is done.
    pub action: Action,
    /// Starve: how long, simulated s.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub for_s: Option<f64>,
    /// Starve: the share of wall time the node may run, in (0, 1).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cpu_share: Option<f64>,
}

/// A fault schedule and the bounds its invariants are checked against.
#[derive(Clone, Debug, PartialEq, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct FaultSchedule {
    /// Slack over `link.timeout_s` for process scheduling and the recording period, s.
    #[serde(default = "default_slack")]
    pub slack_s: f64,
    /// A follower tracks again within this of a recovery, s.
    #[serde(default = "default_recovery")]
    pub recovery_s: f64,
    /// The growth of a node's resident set it may show, KiB.
    #[serde(default = "default_memory")]
    pub memory_growth_kib: u64,
    /// The faults, in time order once loaded.
    #[serde(default, rename = "fault")]
    pub faults: Vec<Fault>,
}

fn default_slack() -> f64 {
    0.3
}
fn default_recovery() -> f64 {
    1.0
}
fn default_memory() -> u64 {
    8 * 1024
}

/// Why a schedule cannot run.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ScheduleError {
    /// The file could not be read.
    #[error("reading the fault schedule {path}: {source}")]
    Read {
        /// The file.
        path: String,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// The file is not a schedule (TOML syntax, an unknown field or action).
    #[error("fault schedule: {0}")]
    Parse(String),
    /// A fault does not fit the scenario or the faults before it.
    #[error("fault schedule: fault[{index}].{field}: {why}")]
    Invalid {
        /// The fault's position in the file.
        index: usize,
        /// The field at fault.
        field: &'static str,
        /// What is wrong and the fix.
        why: String,
    },
}

impl FaultSchedule {
    /// Parses and checks a schedule file against `scenario`.
    pub fn load(path: &std::path::Path, scenario: &Scenario) -> Result<Self, ScheduleError> {
        let text = std::fs::read_to_string(path).map_err(|source| ScheduleError::Read {
            path: path.display().to_string(),
            source,
        })?;
        Self::parse(&text, scenario)
    }

    /// Parses and checks a schedule's text against `scenario`; the faults come back sorted
    /// by time (ties keep their order in the file).
    pub fn parse(text: &str, scenario: &Scenario) -> Result<Self, ScheduleError> {
        let mut s: FaultSchedule =
            toml::from_str(text).map_err(|e| ScheduleError::Parse(e.to_string()))?;
        s.check(scenario)?;
        s.faults.sort_by(|a, b| a.at_s.total_cmp(&b.at_s));
        Ok(s)
    }

    fn check(&self, scenario: &Scenario) -> Result<(), ScheduleError> {
        let bad = |index, field, why: String| ScheduleError::Invalid { index, field, why };
        let top = |field: &str, why: String| ScheduleError::Parse(format!("{field}: {why}"));
        if !(self.slack_s.is_finite() && self.slack_s >= 0.0) {
            return Err(top(
                "slack_s",
                format!("is {}; use seconds ≥ 0", self.slack_s),
            ));
        }
        if !(self.recovery_s.is_finite() && self.recovery_s > 0.0) {
            return Err(top(
                "recovery_s",
                format!("is {}; use seconds > 0", self.recovery_s),
            ));
        }
        let ids: Vec<&str> = scenario.robots.iter().map(|r| r.id.as_str()).collect();
        let mut order: Vec<(usize, &Fault)> = self.faults.iter().enumerate().collect();
        order.sort_by(|a, b| a.1.at_s.total_cmp(&b.1.at_s));
        // Each node's state as the faults leave it, in time order.
        let mut state: Vec<NodeState> = vec![NodeState::Running; ids.len()];
        for (i, f) in order {
            if !(f.at_s.is_finite() && f.at_s >= 0.0 && f.at_s < scenario.duration_s) {
                return Err(bad(
                    i,
                    "at_s",
                    format!(
                        "is {}; use a time in [0, {}) s, within duration_s",
                        f.at_s, scenario.duration_s
                    ),
                ));
            }
            let Some(n) = ids.iter().position(|id| *id == f.node) else {
                return Err(bad(
                    i,
                    "node",
                    format!(
                        "{:?} is no robot of the scenario; use one of {}",
                        f.node,
                        ids.join(", ")
                    ),
                ));
            };
            let starve_fields = f.for_s.is_some() || f.cpu_share.is_some();
            if f.action != Action::Starve && starve_fields {
                return Err(bad(
                    i,
                    "for_s",
                    format!(
                        "for_s and cpu_share belong to starve faults, not {}; remove them",
                        f.action.name()
                    ),
                ));
            }
            state[n] = state[n].after(f).map_err(|why| bad(i, "action", why))?;
            if let Some(end) = state[n].starved_until() {
                if end > scenario.duration_s {
                    return Err(bad(
                        i,
                        "for_s",
                        format!(
                            "the starvation ends at {end} s, after duration_s ({} s); shorten it",
                            scenario.duration_s
                        ),
                    ));
                }
            }
        }
        Ok(())
    }
}

/// What the faults before it left a node as.
#[derive(Clone, Copy, Debug, PartialEq)]
enum NodeState {
    Running,
    Killed,
    Frozen,
    Starved { until_s: f64 },
}

impl NodeState {
    fn starved_until(self) -> Option<f64> {
        match self {
            NodeState::Starved { until_s } => Some(until_s),
            _ => None,
        }
    }

    /// The state after fault `f`, or why `f` cannot happen now (with the fix).
    fn after(self, f: &Fault) -> Result<NodeState, String> {
        let now = match self {
            NodeState::Starved { until_s } if f.at_s >= until_s => NodeState::Running,
            s => s,
        };
        let busy = |what: &str| {
            format!(
                "{} of {:?} at {} s while it is {what}; move it or add the fault that ends that first",
                f.action.name(),
                f.node,
                f.at_s
            )
        };
        match (f.action, now) {
            (Action::Kill, NodeState::Running | NodeState::Frozen) => Ok(NodeState::Killed),
            (Action::Restart, NodeState::Killed) => Ok(NodeState::Running),
            (Action::Stop, NodeState::Running) => Ok(NodeState::Frozen),
            (Action::Cont, NodeState::Frozen) => Ok(NodeState::Running),
            (Action::Starve, NodeState::Running) => {
                let for_s = f.for_s.ok_or_else(|| {
                    "a starve fault needs for_s (seconds, > 0); add it".to_string()
                })?;
                let share = f.cpu_share.unwrap_or(0.2);
                if !(for_s.is_finite() && for_s > 0.0) {
                    return Err(format!("for_s is {for_s}; use seconds > 0"));
                }
                if !(share > 0.0 && share < 1.0) {
                    return Err(format!(
                        "cpu_share is {share}; use a share in (0, 1), e.g. 0.2"
                    ));
                }
                Ok(NodeState::Starved {
                    until_s: f.at_s + for_s,
                })
            }
            (Action::Restart, _) => Err(format!(
                "restart of {:?} at {} s, which is not killed then; kill it first",
                f.node, f.at_s
            )),
            (Action::Cont, _) => Err(format!(
                "cont of {:?} at {} s, which is not stopped then; stop it first",
                f.node, f.at_s
            )),
            (_, NodeState::Killed) => Err(busy("killed")),
            (_, NodeState::Frozen) => Err(busy("stopped")),
            (_, NodeState::Starved { .. }) => Err(busy("starved")),
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // a test fails loudly on the first surprise
mod tests {
    use super::*;

    fn scenario() -> Scenario {
        Scenario::star_fleet(3, 10.0).unwrap()
    }

    fn err(text: &str) -> String {
        FaultSchedule::parse(text, &scenario())
            .unwrap_err()
            .to_string()
    }

    #[test]
    fn a_schedule_loads_sorted_with_its_defaults() {
        let s = scenario();
        let f1 = &s.robots[1].id;
        let text = format!(
            "[[fault]]\nat_s = 6\nnode = \"{f1}\"\naction = \"restart\"\n\
             [[fault]]\nat_s = 4\nnode = \"{f1}\"\naction = \"kill\"\n\
             [[fault]]\nat_s = 1\nnode = \"{f1}\"\naction = \"starve\"\nfor_s = 2\n"
        );
        let sch = FaultSchedule::parse(&text, &s).unwrap();
        let times: Vec<f64> = sch.faults.iter().map(|f| f.at_s).collect();
        assert_eq!(times, [1.0, 4.0, 6.0]);
        assert_eq!(
            (sch.slack_s, sch.recovery_s, sch.memory_growth_kib),
            (0.3, 1.0, 8192)
        );
    }

    #[test]
    fn a_wrong_fault_is_named_with_its_field_and_fix() {
        let s = scenario();
        let f1 = s.robots[1].id.clone();
        let e = err("[[fault]]\nat_s = 1\nnode = \"nobody\"\naction = \"kill\"\n");
        assert!(
            e.contains("fault[0].node") && e.contains("use one of"),
            "{e}"
        );
        let e = err(&format!(
            "[[fault]]\nat_s = 1\nnode = \"{f1}\"\naction = \"restart\"\n"
        ));
        assert!(
            e.contains("fault[0].action") && e.contains("kill it first"),
            "{e}"
        );
        let e = err(&format!(
            "[[fault]]\nat_s = 1\nnode = \"{f1}\"\naction = \"cont\"\n"
        ));
        assert!(e.contains("stop it first"), "{e}");
        let e = err(&format!(
            "[[fault]]\nat_s = 11\nnode = \"{f1}\"\naction = \"kill\"\n"
        ));
        assert!(
            e.contains("fault[0].at_s") && e.contains("within duration_s"),
            "{e}"
        );
        let e = err(&format!(
            "[[fault]]\nat_s = 1\nnode = \"{f1}\"\naction = \"starve\"\n"
        ));
        assert!(e.contains("needs for_s"), "{e}");
        let e = err(&format!(
            "[[fault]]\nat_s = 1\nnode = \"{f1}\"\naction = \"starve\"\nfor_s = 1\ncpu_share = 1.5\n"
        ));
        assert!(e.contains("cpu_share is 1.5"), "{e}");
        let e = err(&format!(
            "[[fault]]\nat_s = 1\nnode = \"{f1}\"\naction = \"kill\"\nfor_s = 1\n"
        ));
        assert!(
            e.contains("fault[0].for_s") && e.contains("remove them"),
            "{e}"
        );
        let e = err(&format!(
            "[[fault]]\nat_s = 1\nnode = \"{f1}\"\naction = \"starve\"\nfor_s = 1\n\
             [[fault]]\nat_s = 1.5\nnode = \"{f1}\"\naction = \"stop\"\n"
        ));
        assert!(
            e.contains("fault[1].action") && e.contains("while it is starved"),
            "{e}"
        );
        let e = err(&format!(
            "[[fault]]\nat_s = 1\nnode = \"{f1}\"\naction = \"explode\"\n"
        ));
        assert!(e.contains("explode") && e.contains("kill"), "{e}");
        let e = err("slack_s = -1\n");
        assert!(e.contains("slack_s"), "{e}");
        let e = err(&format!(
            "[[fault]]\nat = 1\nnode = \"{f1}\"\naction = \"kill\"\n"
        ));
        assert!(e.contains("at"), "{e}");
    }
}
