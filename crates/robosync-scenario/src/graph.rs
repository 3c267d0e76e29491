//! The coupling graph a scenario's `[topology]` describes.

use crate::error::{FieldError, ScenarioError};
use crate::schema::{Scenario, TopologyKind};
use robosync_core::graph::Digraph;
use robosync_core::Vec2;

impl Scenario {
    /// The coupling graph over `robots` (index = position in the list). Call on a validated
    /// scenario; otherwise the first problem is returned as a field error.
    pub fn graph(&self) -> Result<Digraph, FieldError> {
        let leader = self.leader_index();
        let n = self.robots.len();
        let followers: Vec<usize> = (0..n).filter(|&i| i != leader).collect();
        let mut edges: Vec<(usize, usize)> = Vec::new();
        match self.topology.kind {
            TopologyKind::Star => edges.extend(followers.iter().map(|&i| (i, leader))),
            TopologyKind::Chain | TopologyKind::Ring => {
                let mut prev = leader;
                for &i in &followers {
                    edges.push((i, prev));
                    prev = i;
                }
                if self.topology.kind == TopologyKind::Ring && followers.len() > 1 {
                    edges.push((followers[0], prev));
                }
            }
            TopologyKind::Complete => {
                for &i in &followers {
                    edges.push((i, leader));
                    edges.extend(followers.iter().filter(|&&j| j != i).map(|&j| (i, j)));
                }
            }
            TopologyKind::KNearest => {
                let k = self.topology.k.unwrap_or(0);
                let start = |i: usize| Vec2::new(self.robots[i].x_m, self.robots[i].y_m);
                for &i in &followers {
                    let mut others: Vec<usize> = (0..n).filter(|&j| j != i).collect();
                    // Stable sort: equal distances keep list order.
                    others.sort_by(|&a, &b| {
                        (start(a) - start(i))
                            .norm_sq()
                            .total_cmp(&(start(b) - start(i)).norm_sq())
                    });
                    edges.extend(others.into_iter().take(k).map(|j| (i, j)));
                }
            }
            TopologyKind::Edges => {
                for (e, [listener, sender]) in self.topology.edges.iter().enumerate() {
                    let find = |id: &String, side: usize| {
                        self.robots
                            .iter()
                            .position(|r| &r.id == id)
                            .ok_or_else(|| FieldError {
                                field: format!("topology.edges[{e}][{side}]"),
                                value: crate::error::fmt_toml(id),
                                allowed: format!(
                                    "the id of a robot in `robots`: {}",
                                    self.robots
                                        .iter()
                                        .map(|r| r.id.as_str())
                                        .collect::<Vec<_>>()
                                        .join(", ")
                                ),
                            })
                    };
                    let (i, j) = (find(listener, 0)?, find(sender, 1)?);
                    if i == leader {
                        return Err(FieldError {
                            field: format!("topology.edges[{e}]"),
                            value: crate::error::fmt_toml(&[listener, sender]),
                            allowed: "no edge into the leader (it tracks the desired trajectory and listens to nobody): remove this edge".into(),
                        });
                    }
                    edges.push((i, j));
                }
            }
        }
        if let Some(pinned) = &self.topology.pinned {
            let mut pin = vec![false; n];
            for (k, id) in pinned.iter().enumerate() {
                match self.robots.iter().position(|r| &r.id == id) {
                    Some(i) if i != leader => pin[i] = true,
                    _ => return Err(FieldError {
                        field: format!("topology.pinned[{k}]"),
                        value: crate::error::fmt_toml(id),
                        allowed:
                            "the id of a follower in `robots` (the leader is not pinned to itself)"
                                .into(),
                    }),
                }
            }
            edges.retain(|&(i, j)| j != leader || pin[i]);
            for (i, &p) in pin.iter().enumerate() {
                if p && !edges.contains(&(i, leader)) {
                    edges.push((i, leader));
                }
            }
        }
        Digraph::from_edges(n, &edges).map_err(|e| FieldError {
            field: "topology.edges".into(),
            value: crate::error::fmt_toml(&self.topology.edges),
            allowed: format!("a simple directed graph: {e}"),
        })
    }
}

/// The coupling graph of a validated scenario (a field error becomes a [`ScenarioError`]).
pub fn graph_of(scenario: &Scenario) -> Result<Digraph, ScenarioError> {
    scenario
        .graph()
        .map_err(|e| ScenarioError::Invalid(vec![e]))
}
