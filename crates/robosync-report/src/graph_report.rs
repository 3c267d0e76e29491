//! Graph diagnostics: who hears the leader, through how many relays, and how fast the
//! followers can synchronise (docs/design.md §1).
//!
//! With `γ_ij = 1` when follower `i` listens to robot `j` and `g_i = γ_{i,ℓ}` the pinning gains,
//! the linearised synchronisation errors of the followers evolve with the leader-pinned matrix
//! `M = L_f + G` (`L_f` the Laplacian of the follower-to-follower edges, `G = diag(g_i)`). Its
//! eigenvalues have positive real parts exactly when every follower is reachable from the
//! leader, and the smallest real part bounds the convergence rate of the consensus part of the
//! loop. For an undirected graph the algebraic connectivity λ₂ of `L` is reported as well.
//!
//! # Design choice: eigenvalues per strongly connected component
//!
//! Ordered by the strongly connected components of the follower graph (senders' components
//! first), `M` is block lower triangular, so its spectrum is the union of the spectra of the
//! diagonal blocks. [`GraphReport`] computes it that way: a component of one follower (every
//! follower of a star, a chain or any other acyclic graph) contributes its diagonal entry, its
//! in-degree, *exactly*; a symmetric block goes through a symmetric eigensolver and only the
//! other blocks through a real Schur decomposition (nalgebra). A dense Schur decomposition of
//! a chain's pinned matrix, a single Jordan block, would return eigenvalues scattered on a
//! circle of radius ≈ ε^(1/n) around 1 instead of 1; by components it is exact, and a star of
//! 10⁶ followers costs O(n).

use nalgebra::DMatrix;
use robosync_core::graph::Digraph;
use robosync_plot::{palette, Annotation, Figure, Panel, Rgb};
use robosync_scenario::{Role, Scenario, ScenarioError};
use serde::Serialize;

/// Dense matrices (`L`, `A`, `L_f + G`) are included for graphs of at most this many robots.
pub const MATRIX_MAX_ROBOTS: usize = 50;
/// The spectrum is computed when no strongly connected component of the follower graph has
/// more followers than this (a dense O(k³) eigenproblem per component).
pub const SPECTRUM_MAX_COMPONENT: usize = 500;
/// Every eigenvalue is listed for at most this many followers; above, only the summary.
pub const EIGENVALUE_LIST_MAX: usize = 1000;
/// λ₂ of an undirected graph is computed for at most this many robots.
pub const LAMBDA2_MAX_ROBOTS: usize = 500;
/// The graph is drawn for at most this many robots.
pub const DRAWING_MAX_ROBOTS: usize = 200;
/// A real part counts as positive above this (the eigenvalues of an integer matrix of small
/// size are accurate far below it; an unreachable follower gives an exact 0).
pub const POSITIVE_TOLERANCE: f64 = 1e-9;

/// Why the diagnostics could not be computed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum GraphReportError {
    /// The scenario's graph could not be built (validate the scenario first).
    #[error(transparent)]
    Scenario(#[from] ScenarioError),
    /// The Schur iteration did not converge for a component.
    #[error("the eigenvalues of a {size}×{size} block of L_f + G did not converge; report this graph as a bug")]
    NoConvergence {
        /// Size of the block.
        size: usize,
    },
    /// The robot ids do not match the graph.
    #[error("{ids} robot ids for a graph of {nodes} nodes; give one id per node")]
    IdCount {
        /// Number of ids given.
        ids: usize,
        /// Number of nodes.
        nodes: usize,
    },
}

/// A complex eigenvalue.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Eigenvalue {
    /// Real part.
    pub re: f64,
    /// Imaginary part.
    pub im: f64,
}

/// One robot of the graph.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct NodeReport {
    /// Robot id.
    pub id: String,
    /// Leader or follower.
    pub role: Role,
    /// Hops from the leader (0 for the leader; `None` when unreachable).
    pub depth: Option<usize>,
    /// How many robots this one listens to (`d_i`).
    pub in_degree: usize,
    /// How many robots listen to this one.
    pub out_degree: usize,
    /// The robots it listens to, by id.
    pub listens_to: Vec<String>,
}

/// Reachability from the leader.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Reachability {
    /// Every follower is reachable (the graph has a spanning tree rooted at the leader).
    pub all_reachable: bool,
    /// Ids of the robots that are not.
    pub unreachable: Vec<String>,
    /// Largest depth over the reachable robots (the longest relay).
    pub max_depth: usize,
}

/// Dense matrices, row-major, rows and columns in robot order (`pinned`: followers only).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Matrices {
    /// Row/column order of `laplacian` and `coupling`.
    pub ids: Vec<String>,
    /// `L = D − Γ` (in-degree).
    pub laplacian: Vec<Vec<f64>>,
    /// `A = −L`.
    pub coupling: Vec<Vec<f64>>,
    /// Row/column order of `pinned` (the followers).
    pub follower_ids: Vec<String>,
    /// `L_f + G`.
    pub pinned: Vec<Vec<f64>>,
}

/// The spectrum of the leader-pinned matrix and, for undirected graphs, λ₂.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Spectrum {
    /// λ₂ of `L` when the whole graph is undirected (`None` otherwise: a leader that listens
    /// to nobody makes the graph directed).
    pub laplacian_lambda2: Option<f64>,
    /// λ₂ of the follower-to-follower Laplacian when those edges are undirected and there are
    /// some.
    pub follower_lambda2: Option<f64>,
    /// Number of eigenvalues of `L_f + G` (= number of followers).
    pub count: usize,
    /// The eigenvalues of `L_f + G`, sorted by real then imaginary part (empty above
    /// [`EIGENVALUE_LIST_MAX`] followers).
    pub pinned_eigenvalues: Vec<Eigenvalue>,
    /// Smallest real part: the convergence-rate bound (`None` without followers).
    pub min_real_part: Option<f64>,
    /// Largest real part.
    pub max_real_part: Option<f64>,
    /// Largest |imaginary part| (0 for graphs whose components are acyclic or symmetric).
    pub max_abs_imag_part: f64,
    /// Every real part > [`POSITIVE_TOLERANCE`].
    pub all_real_parts_positive: bool,
    /// Size of the largest strongly connected component of the follower graph.
    pub largest_component: usize,
}

/// Everything `robosync graph` reports.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct GraphReport {
    /// Scenario name.
    pub scenario: String,
    /// Number of robots, leader included.
    pub robots: usize,
    /// Number of listening edges.
    pub edges: usize,
    /// The leader's id.
    pub leader: String,
    /// False when `γ_ij = γ_ji` for every pair.
    pub directed: bool,
    /// Reachability from the leader.
    pub reachability: Reachability,
    /// Per-robot depth and degrees, in scenario order.
    pub nodes: Vec<NodeReport>,
    /// Dense matrices (up to [`MATRIX_MAX_ROBOTS`] robots).
    pub matrices: Option<Matrices>,
    /// Spectrum (when the largest component has at most [`SPECTRUM_MAX_COMPONENT`] followers).
    pub spectrum: Option<Spectrum>,
    /// What was left out and why.
    pub omitted: Vec<String>,
}

fn rows(flat: &[f64], n: usize) -> Vec<Vec<f64>> {
    if n == 0 {
        return Vec::new();
    }
    flat.chunks(n).map(<[f64]>::to_vec).collect()
}

impl GraphReport {
    /// The diagnostics of a validated scenario.
    pub fn of_scenario(scenario: &Scenario) -> Result<Self, GraphReportError> {
        let graph = scenario
            .graph()
            .map_err(|e| ScenarioError::Invalid(vec![e]))?;
        let ids: Vec<String> = scenario.robots.iter().map(|r| r.id.clone()).collect();
        Self::of_graph(&scenario.name, &graph, scenario.leader_index(), &ids)
    }

    /// The diagnostics of `graph` with `leader` as the root and `ids[i]` naming node `i`.
    pub fn of_graph(
        name: &str,
        graph: &Digraph,
        leader: usize,
        ids: &[String],
    ) -> Result<Self, GraphReportError> {
        let n = graph.len();
        if ids.len() != n || leader >= n {
            return Err(GraphReportError::IdCount {
                ids: ids.len(),
                nodes: n,
            });
        }
        let depth = graph.depth_from(leader);
        let unreachable: Vec<String> = graph
            .unreachable_from(leader)
            .into_iter()
            .map(|i| ids[i].clone())
            .collect();
        let nodes: Vec<NodeReport> = (0..n)
            .map(|i| NodeReport {
                id: ids[i].clone(),
                role: if i == leader {
                    Role::Leader
                } else {
                    Role::Follower
                },
                depth: depth[i],
                in_degree: graph.in_degree(i),
                out_degree: graph.out_degree(i),
                listens_to: graph
                    .in_neighbors(i)
                    .iter()
                    .map(|&j| ids[j].clone())
                    .collect(),
            })
            .collect();
        let reachability = Reachability {
            all_reachable: unreachable.is_empty(),
            unreachable,
            max_depth: depth.iter().flatten().copied().max().unwrap_or(0),
        };
        let followers: Vec<usize> = (0..n).filter(|&i| i != leader).collect();
        let mut omitted = Vec::new();
        let matrices = if n <= MATRIX_MAX_ROBOTS {
            Some(Matrices {
                ids: ids.to_vec(),
                laplacian: rows(&graph.laplacian(), n),
                coupling: rows(&graph.coupling_matrix(), n),
                follower_ids: followers.iter().map(|&i| ids[i].clone()).collect(),
                pinned: rows(&graph.pinned_laplacian(leader), followers.len()),
            })
        } else {
            omitted.push(format!(
                "matrices: {n} robots > {MATRIX_MAX_ROBOTS}; the dense L, A and L_f + G are shown for small graphs only"
            ));
            None
        };
        let spectrum = spectrum(graph, leader, &mut omitted)?;
        Ok(GraphReport {
            scenario: name.to_string(),
            robots: n,
            edges: graph.edge_count(),
            leader: ids[leader].clone(),
            directed: !graph.is_symmetric(),
            reachability,
            nodes,
            matrices,
            spectrum,
            omitted,
        })
    }

    /// A text report for a terminal.
    pub fn human(&self) -> String {
        use std::fmt::Write as _;
        let mut s = String::new();
        let _ = writeln!(
            s,
            "graph of {}: {} robots, {} edges ({}), leader {}",
            self.scenario,
            self.robots,
            self.edges,
            if self.directed {
                "directed"
            } else {
                "undirected"
            },
            self.leader
        );
        let r = &self.reachability;
        if r.all_reachable {
            let _ = writeln!(
                s,
                "reachability: every follower hears the leader, through at most {} hop(s)",
                r.max_depth
            );
        } else {
            let _ = writeln!(
                s,
                "reachability: NOT reachable from the leader: {}",
                r.unreachable.join(", ")
            );
        }
        if self.nodes.len() <= MATRIX_MAX_ROBOTS {
            let w = self
                .nodes
                .iter()
                .map(|n| n.id.len())
                .max()
                .unwrap_or(2)
                .max(5);
            let _ = writeln!(
                s,
                "  {:<w$}  {:<8}  {:>5}  {:>3}  {:>3}  listens to",
                "robot", "role", "depth", "in", "out"
            );
            for n in &self.nodes {
                let depth = n.depth.map_or("-".to_string(), |d| d.to_string());
                let role = match n.role {
                    Role::Leader => "leader",
                    Role::Follower => "follower",
                };
                let _ = writeln!(
                    s,
                    "  {:<w$}  {:<8}  {:>5}  {:>3}  {:>3}  {}",
                    n.id,
                    role,
                    depth,
                    n.in_degree,
                    n.out_degree,
                    if n.listens_to.is_empty() {
                        "-".to_string()
                    } else {
                        n.listens_to.join(", ")
                    }
                );
            }
        }
        if let Some(m) = &self.matrices {
            write_matrix(&mut s, "Laplacian L = D − Γ", &m.ids, &m.laplacian);
            write_matrix(&mut s, "coupling A = −L", &m.ids, &m.coupling);
            write_matrix(&mut s, "leader-pinned L_f + G", &m.follower_ids, &m.pinned);
        }
        if let Some(sp) = &self.spectrum {
            if let Some(l2) = sp.laplacian_lambda2 {
                let _ = writeln!(s, "algebraic connectivity λ₂(L) = {l2:.6}");
            }
            if let Some(l2) = sp.follower_lambda2 {
                let _ = writeln!(s, "followers' graph is undirected: λ₂(L_f) = {l2:.6}");
            }
            let _ = writeln!(s, "eigenvalues of L_f + G ({}):", sp.count);
            if sp.pinned_eigenvalues.len() <= 60 {
                for e in &sp.pinned_eigenvalues {
                    let _ = writeln!(s, "  {}", fmt_complex(*e));
                }
            } else if !sp.pinned_eigenvalues.is_empty() {
                let _ = writeln!(s, "  ({} values; see --json)", sp.pinned_eigenvalues.len());
            }
            match sp.min_real_part {
                Some(m) => {
                    let _ = writeln!(
                        s,
                        "smallest real part {m:.6} (convergence-rate bound); largest |Im| {:.6}; all real parts > 0: {}",
                        sp.max_abs_imag_part,
                        if sp.all_real_parts_positive { "yes" } else { "NO" }
                    );
                }
                None => {
                    let _ = writeln!(s, "no followers");
                }
            }
        }
        for o in &self.omitted {
            let _ = writeln!(s, "omitted: {o}");
        }
        s
    }

    /// A drawing of the graph: leader red, followers blue, arrows sender → listener, ids as
    /// labels; layered by depth when every edge goes one layer deeper, else on a circle.
    /// `None` above [`DRAWING_MAX_ROBOTS`] robots.
    pub fn figure(&self, graph: &Digraph) -> Option<Figure> {
        let n = self.nodes.len();
        if n > DRAWING_MAX_ROBOTS || n != graph.len() {
            return None;
        }
        let leader = self
            .nodes
            .iter()
            .position(|r| r.role == Role::Leader)
            .unwrap_or(0);
        let depth: Vec<Option<usize>> = self.nodes.iter().map(|r| r.depth).collect();
        let layered = self.reachability.all_reachable
            && graph.edges().all(|(i, j)| match (depth[i], depth[j]) {
                (Some(di), Some(dj)) => di == dj + 1,
                _ => false,
            });
        let (w, h) = (Figure::DEFAULT_WIDTH_PX, Figure::DEFAULT_HEIGHT_PX);
        let layout = if layered {
            layered_layout(graph, &depth)
        } else {
            circle_layout(n, leader)
        };
        let radius_px: u32 = match n {
            0..=12 => 30,
            13..=30 => 22,
            31..=80 => 14,
            _ => 9,
        };
        // Pixels per data unit, roughly (the plot area is about 85 % of the figure).
        let (xs, ys) = extent(&layout);
        let pad = 0.6_f64.max(0.12 * xs.max(ys));
        let (mut x0, mut x1) = (
            layout.iter().map(|p| p.0).fold(f64::INFINITY, f64::min) - pad,
            layout.iter().map(|p| p.0).fold(f64::NEG_INFINITY, f64::max) + pad,
        );
        let (y0, y1) = (
            layout.iter().map(|p| p.1).fold(f64::INFINITY, f64::min) - pad,
            layout.iter().map(|p| p.1).fold(f64::NEG_INFINITY, f64::max) + pad,
        );
        if !layered {
            // Equal aspect: widen x so a circle stays round in a landscape figure.
            let want = (y1 - y0) * f64::from(w) / f64::from(h);
            let grow = (want - (x1 - x0)).max(0.0) / 2.0;
            x0 -= grow;
            x1 += grow;
        }
        let px_per_y = 0.82 * f64::from(h) / (y1 - y0);
        let px_per_x = 0.9 * f64::from(w) / (x1 - x0);
        let label_gap_y = (f64::from(radius_px) + 20.0) / px_per_y;
        let label_gap_x = (f64::from(radius_px) + 20.0) / px_per_x;
        // Rows closer than a label's height: labels go to the right of the nodes.
        let row_px = layered_row_spacing(&layout) * px_per_y;
        let beside = layered && row_px < 2.0 * f64::from(radius_px) + 34.0;
        let text_scale = if n > 60 { 0.7 } else { 1.0 };

        let color_of = |i: usize| -> Rgb {
            if i == leader {
                palette::LEADER
            } else {
                palette::FOLLOWER
            }
        };
        let mut panel = Panel::new(subtitle(self), "", "")
            .with_hidden_axes()
            .with_x_range(x0, x1)
            .with_y_range(y0, y1);
        let arrow_w = if n > 80 { 2 } else { 3 };
        for (i, j) in graph.edges() {
            panel = panel.with_annotation(Annotation::Arrow {
                from: layout[j],
                to: layout[i],
                color: if j == leader {
                    Rgb::new(200, 90, 90)
                } else {
                    palette::GREY
                },
                width_px: arrow_w,
                trim_px: radius_px + 3,
            });
        }
        for (i, &p) in layout.iter().enumerate() {
            let c = color_of(i);
            panel = panel.with_annotation(Annotation::Circle {
                center: p,
                radius_px,
                color: c,
                fill: Some(if depth[i].is_none() {
                    Rgb::new(255, 255, 255)
                } else {
                    lighten(c)
                }),
            });
        }
        // Labels: below the node in the layered drawing, outward on the circle.
        let (cx, cy) = centroid(&layout);
        for (i, p) in layout.iter().enumerate() {
            let at = if beside {
                // Centred text: shift by the radius plus half the label's width (≈ 15 px a
                // character at the default tick size).
                let half = 7.5 * text_scale * self.nodes[i].id.chars().count() as f64;
                (p.0 + (f64::from(radius_px) + 8.0 + half) / px_per_x, p.1)
            } else if layered {
                (p.0, p.1 - label_gap_y)
            } else {
                let (dx, dy) = (p.0 - cx, p.1 - cy);
                let r = (dx * dx + dy * dy).sqrt().max(1e-12);
                (p.0 + dx / r * label_gap_x * 1.4, p.1 + dy / r * label_gap_y)
            };
            let text = match depth[i] {
                Some(_) => self.nodes[i].id.clone(),
                None => format!("{} (unreachable)", self.nodes[i].id),
            };
            panel = panel.with_annotation(Annotation::Text {
                at,
                text,
                color: Rgb::new(30, 30, 30),
                scale: text_scale,
            });
        }
        if layered {
            let top =
                layout.iter().map(|p| p.1).fold(f64::NEG_INFINITY, f64::max) + 1.3 * label_gap_y;
            let max_depth = depth.iter().flatten().copied().max().unwrap_or(0);
            for d in 0..=max_depth {
                let x = layout
                    .iter()
                    .zip(&depth)
                    .find(|(_, dd)| **dd == Some(d))
                    .map(|(p, _)| p.0);
                if let Some(x) = x {
                    panel = panel.with_annotation(Annotation::Text {
                        at: (x, top),
                        text: format!("depth {d}"),
                        color: palette::GREY,
                        scale: 0.9,
                    });
                }
            }
        } else {
            panel = panel.with_equal_aspect();
        }
        Some(
            Figure::new(format!(
                "Communication graph of {}: leader red, followers blue",
                self.scenario
            ))
            .with_panel(panel),
        )
    }
}

fn subtitle(r: &GraphReport) -> String {
    let reach = if r.reachability.all_reachable {
        format!("max depth {}", r.reachability.max_depth)
    } else {
        format!("unreachable: {}", r.reachability.unreachable.join(", "))
    };
    match r.spectrum.as_ref().and_then(|s| s.min_real_part) {
        Some(m) => format!(
            "{} robots, {} edges (sender → listener), {reach}, min Re λ(L_f + G) = {m:.4}",
            r.robots, r.edges
        ),
        None => format!(
            "{} robots, {} edges (sender → listener), {reach}",
            r.robots, r.edges
        ),
    }
}

/// Smallest vertical distance between two nodes of the same column (∞ when none share one).
fn layered_row_spacing(p: &[(f64, f64)]) -> f64 {
    let mut best = f64::INFINITY;
    for (a, pa) in p.iter().enumerate() {
        for pb in &p[a + 1..] {
            if pa.0 == pb.0 {
                best = best.min((pa.1 - pb.1).abs());
            }
        }
    }
    best
}

fn lighten(c: Rgb) -> Rgb {
    let l = |v: u8| (u16::from(v) + (255 - u16::from(v)) * 3 / 4) as u8;
    Rgb::new(l(c.r), l(c.g), l(c.b))
}

fn extent(p: &[(f64, f64)]) -> (f64, f64) {
    let span = |f: fn(&(f64, f64)) -> f64| {
        let lo = p.iter().map(f).fold(f64::INFINITY, f64::min);
        let hi = p.iter().map(f).fold(f64::NEG_INFINITY, f64::max);
        if hi >= lo {
            hi - lo
        } else {
            0.0
        }
    };
    (span(|q| q.0), span(|q| q.1))
}

fn centroid(p: &[(f64, f64)]) -> (f64, f64) {
    let k = p.len().max(1) as f64;
    (
        p.iter().map(|q| q.0).sum::<f64>() / k,
        p.iter().map(|q| q.1).sum::<f64>() / k,
    )
}

/// Columns by depth (left to right), nodes of a column spread vertically and ordered by the
/// mean row of the robots they listen to (fewer crossings).
fn layered_layout(graph: &Digraph, depth: &[Option<usize>]) -> Vec<(f64, f64)> {
    let n = graph.len();
    let max_depth = depth.iter().flatten().copied().max().unwrap_or(0);
    let mut pos = vec![(0.0, 0.0); n];
    let mut layers: Vec<Vec<usize>> = vec![Vec::new(); max_depth + 1];
    for (i, d) in depth.iter().enumerate() {
        if let Some(d) = d {
            layers[*d].push(i);
        }
    }
    let tallest = layers.iter().map(Vec::len).max().unwrap_or(1).max(1);
    // Column spacing: wide enough that the drawing is landscape, at least 1 row spacing.
    let dx = if max_depth == 0 {
        1.0
    } else {
        (1.6 * (tallest as f64 - 1.0) / max_depth as f64).max(1.0)
    };
    let mut row = vec![0.0; n];
    for (d, layer) in layers.iter_mut().enumerate() {
        if d > 0 {
            let key = |i: usize| {
                let s = graph.in_neighbors(i);
                s.iter().map(|&j| row[j]).sum::<f64>() / s.len().max(1) as f64
            };
            // Highest mean row first: the first node of a layer is drawn at the top.
            layer.sort_by(|&a, &b| key(b).total_cmp(&key(a)).then(a.cmp(&b)));
        }
        let k = layer.len() as f64;
        for (r, &i) in layer.iter().enumerate() {
            row[i] = (k - 1.0) / 2.0 - r as f64;
            pos[i] = (d as f64 * dx, row[i]);
        }
    }
    pos
}

/// The leader at the top, the others clockwise in robot order, on a unit circle scaled so
/// neighbours stay about one unit apart.
fn circle_layout(n: usize, leader: usize) -> Vec<(f64, f64)> {
    let radius = (n as f64 / core::f64::consts::TAU).max(1.0);
    let order: Vec<usize> = std::iter::once(leader)
        .chain((0..n).filter(|&i| i != leader))
        .collect();
    let mut pos = vec![(0.0, 0.0); n];
    for (k, &i) in order.iter().enumerate() {
        let a = core::f64::consts::FRAC_PI_2 - core::f64::consts::TAU * k as f64 / n as f64;
        pos[i] = (radius * a.cos(), radius * a.sin());
    }
    pos
}

fn fmt_complex(e: Eigenvalue) -> String {
    if e.im == 0.0 {
        format!("{:.6}", e.re)
    } else {
        format!(
            "{:.6} {} {:.6}i",
            e.re,
            if e.im < 0.0 { "−" } else { "+" },
            e.im.abs()
        )
    }
}

fn write_matrix(s: &mut String, title: &str, ids: &[String], m: &[Vec<f64>]) {
    use std::fmt::Write as _;
    let _ = writeln!(s, "{title} (rows/columns: {}):", ids.join(", "));
    if m.is_empty() {
        let _ = writeln!(s, "  (empty)");
    }
    let w = m
        .iter()
        .flatten()
        .map(|v| format!("{v}").len())
        .max()
        .unwrap_or(1);
    for row in m {
        let cells: Vec<String> = row
            .iter()
            .map(|v| format!("{:>w$}", format!("{}", *v + 0.0)))
            .collect();
        let _ = writeln!(s, "  [{}]", cells.join(" "));
    }
}

/// Strongly connected components of the follower graph (the leader left out).
fn follower_components(graph: &Digraph, leader: usize) -> Vec<Vec<usize>> {
    graph.strongly_connected_components(|i| i != leader)
}

/// The block of `L_f + G` on `members`, row-major.
fn pinned_block(graph: &Digraph, leader: usize, members: &[usize]) -> Vec<f64> {
    let k = members.len();
    let mut m = vec![0.0; k * k];
    for (r, &i) in members.iter().enumerate() {
        m[r * k + r] = graph.in_degree(i) as f64;
        for &j in graph.in_neighbors(i) {
            if j != leader {
                if let Ok(c) = members.binary_search(&j) {
                    m[r * k + c] -= 1.0;
                }
            }
        }
    }
    m
}

fn block_eigenvalues(block: &[f64], k: usize) -> Result<Vec<Eigenvalue>, GraphReportError> {
    if k == 1 {
        return Ok(vec![Eigenvalue {
            re: block[0],
            im: 0.0,
        }]);
    }
    let symmetric = (0..k).all(|i| (0..i).all(|j| block[i * k + j] == block[j * k + i]));
    let m = DMatrix::from_row_slice(k, k, block);
    if symmetric {
        return Ok(m
            .symmetric_eigenvalues()
            .iter()
            .map(|&re| Eigenvalue { re, im: 0.0 })
            .collect());
    }
    let schur = m
        .try_schur(f64::EPSILON, 100_000)
        .ok_or(GraphReportError::NoConvergence { size: k })?;
    Ok(schur
        .complex_eigenvalues()
        .iter()
        .map(|c| Eigenvalue { re: c.re, im: c.im })
        .collect())
}

/// λ₂ of the symmetric Laplacian `l` (n×n), `None` for n < 2.
fn lambda2(l: Vec<f64>, n: usize) -> Option<f64> {
    if n < 2 {
        return None;
    }
    let mut ev: Vec<f64> = DMatrix::from_row_slice(n, n, &l)
        .symmetric_eigenvalues()
        .iter()
        .copied()
        .collect();
    ev.sort_by(f64::total_cmp);
    Some(ev[1])
}

fn spectrum(
    graph: &Digraph,
    leader: usize,
    omitted: &mut Vec<String>,
) -> Result<Option<Spectrum>, GraphReportError> {
    let n = graph.len();
    let comps = follower_components(graph, leader);
    let largest = comps.iter().map(Vec::len).max().unwrap_or(0);
    if largest > SPECTRUM_MAX_COMPONENT {
        omitted.push(format!(
            "spectrum: a strongly connected group of {largest} followers > {SPECTRUM_MAX_COMPONENT} (dense eigenproblem)"
        ));
        return Ok(None);
    }
    let mut eig = Vec::with_capacity(n.saturating_sub(1));
    for c in &comps {
        eig.extend(block_eigenvalues(&pinned_block(graph, leader, c), c.len())?);
    }
    // Round-off below 1e-13 in the imaginary part of a real eigenvalue is reported as 0.
    for e in &mut eig {
        if e.im.abs() < 1e-13 {
            e.im = 0.0;
        }
    }
    eig.sort_by(|a, b| a.re.total_cmp(&b.re).then(a.im.total_cmp(&b.im)));
    let min_re = eig.iter().map(|e| e.re).reduce(f64::min);
    let max_re = eig.iter().map(|e| e.re).reduce(f64::max);
    let max_im = eig.iter().map(|e| e.im.abs()).fold(0.0, f64::max);
    let symmetric = graph.is_symmetric();
    let laplacian_lambda2 = if symmetric && n <= LAMBDA2_MAX_ROBOTS {
        lambda2(graph.laplacian(), n)
    } else {
        None
    };
    // The follower-to-follower graph on its own.
    let followers: Vec<usize> = (0..n).filter(|&i| i != leader).collect();
    let m = followers.len();
    let follower_edges = graph
        .edges()
        .filter(|&(i, j)| i != leader && j != leader)
        .count();
    let follower_sym = graph
        .edges()
        .filter(|&(i, j)| i != leader && j != leader)
        .all(|(i, j)| graph.adjacency(j, i) == 1.0);
    let follower_lambda2 = if follower_edges > 0 && follower_sym && m <= LAMBDA2_MAX_ROBOTS {
        // L_f + G minus G is L_f.
        let mut l = graph.pinned_laplacian(leader);
        for (r, &i) in followers.iter().enumerate() {
            l[r * m + r] -= graph.adjacency(i, leader);
        }
        lambda2(l, m)
    } else {
        None
    };
    let count = eig.len();
    if count > EIGENVALUE_LIST_MAX {
        omitted.push(format!(
            "eigenvalue list: {count} followers > {EIGENVALUE_LIST_MAX}; only the summary is given"
        ));
    }
    Ok(Some(Spectrum {
        laplacian_lambda2,
        follower_lambda2,
        count,
        all_real_parts_positive: eig.iter().all(|e| e.re > POSITIVE_TOLERANCE),
        pinned_eigenvalues: if count > EIGENVALUE_LIST_MAX {
            Vec::new()
        } else {
            eig
        },
        min_real_part: min_re,
        max_real_part: max_re,
        max_abs_imag_part: max_im,
        largest_component: largest,
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ids(n: usize) -> Vec<String> {
        (0..n)
            .map(|i| {
                if i == 0 {
                    "leader".into()
                } else {
                    format!("f{i}")
                }
            })
            .collect()
    }

    fn report(g: &Digraph) -> GraphReport {
        GraphReport::of_graph("t", g, 0, &ids(g.len())).unwrap()
    }

    fn eig(r: &GraphReport) -> Vec<(f64, f64)> {
        r.spectrum
            .as_ref()
            .unwrap()
            .pinned_eigenvalues
            .iter()
            .map(|e| (e.re, e.im))
            .collect()
    }

    #[test]
    fn star_pinned_matrix_is_identity() {
        let r = report(&Digraph::star(6, 0));
        let m = r.matrices.as_ref().unwrap();
        for (a, row) in m.pinned.iter().enumerate() {
            for (b, v) in row.iter().enumerate() {
                assert_eq!(*v, if a == b { 1.0 } else { 0.0 });
            }
        }
        assert_eq!(eig(&r), vec![(1.0, 0.0); 5]);
        let s = r.spectrum.unwrap();
        assert_eq!(s.min_real_part, Some(1.0));
        assert!(s.all_real_parts_positive);
        assert_eq!(s.follower_lambda2, None);
        assert_eq!(s.largest_component, 1);
        assert!(r.directed);
        assert_eq!(r.reachability.max_depth, 1);
    }

    #[test]
    fn chain_eigenvalues_are_exactly_one() {
        // L_f + G is lower bidiagonal with ones on the diagonal: a single Jordan block.
        let r = report(&Digraph::chain(12));
        assert_eq!(eig(&r), vec![(1.0, 0.0); 11]);
        assert_eq!(r.reachability.max_depth, 11);
        let depths: Vec<_> = r.nodes.iter().map(|n| n.depth.unwrap()).collect();
        assert_eq!(depths, (0..12).collect::<Vec<_>>());
    }

    #[test]
    fn directed_ring_of_three_followers_with_one_pinned() {
        // f1 listens to the leader and f3, f2 to f1, f3 to f2:
        // M = [[2,0,−1],[−1,1,0],[0,−1,1]], det(M − λI) = (2 − λ)(1 − λ)² − 1.
        let g = Digraph::from_edges(4, &[(1, 0), (1, 3), (2, 1), (3, 2)]).unwrap();
        let r = report(&g);
        assert_eq!(
            r.matrices.as_ref().unwrap().pinned,
            vec![
                vec![2.0, 0.0, -1.0],
                vec![-1.0, 1.0, 0.0],
                vec![0.0, -1.0, 1.0]
            ]
        );
        let e = eig(&r);
        assert_eq!(e.len(), 3);
        // Hand values: with x = 1 − λ, x³ + x² − 1 = 0; real root x = 0.754877666246693.
        let want = [
            (0.245_122_333_753_307, 0.0),
            (1.877_438_833_123_346_7, -0.744_861_766_619_744_2),
            (1.877_438_833_123_346_7, 0.744_861_766_619_744_2),
        ];
        for ((a, b), (c, d)) in e.iter().zip(want) {
            assert!((a - c).abs() < 1e-12 && (b - d).abs() < 1e-12, "{e:?}");
        }
        for &(re, im) in &e {
            // (2 − λ)(1 − λ)² − 1 = 0 in complex arithmetic.
            let (ar, ai) = (2.0 - re, -im);
            let (br, bi) = (1.0 - re, -im);
            let (sr, si) = (br * br - bi * bi, 2.0 * br * bi);
            let (pr, pi) = (ar * sr - ai * si, ar * si + ai * sr);
            assert!((pr - 1.0).abs() < 1e-12 && pi.abs() < 1e-12);
        }
        let s = r.spectrum.unwrap();
        assert!(s.all_real_parts_positive);
        assert!((s.min_real_part.unwrap() - 0.245_122_333_753_307).abs() < 1e-12);
        assert_eq!(s.largest_component, 3);
    }

    #[test]
    fn complete_graph_spectra() {
        // Undirected complete graph K_n: λ₂(L) = n. Pinned (leader 0): nI − J on n − 1
        // followers, eigenvalues 1 and n (n − 2 times).
        let n = 6;
        let r = report(&Digraph::complete(n));
        assert!(!r.directed);
        let s = r.spectrum.as_ref().unwrap();
        assert!((s.laplacian_lambda2.unwrap() - n as f64).abs() < 1e-12);
        assert!((s.follower_lambda2.unwrap() - (n - 1) as f64).abs() < 1e-12);
        let e = eig(&r);
        assert!((e[0].0 - 1.0).abs() < 1e-12);
        for &(re, im) in &e[1..] {
            assert!((re - n as f64).abs() < 1e-12 && im == 0.0, "{e:?}");
        }
    }

    #[test]
    fn unreachable_followers_give_a_zero_eigenvalue() {
        let g = Digraph::from_edges(5, &[(1, 0), (2, 1), (3, 4), (4, 3)]).unwrap();
        let r = report(&g);
        assert!(!r.reachability.all_reachable);
        assert_eq!(r.reachability.unreachable, vec!["f3", "f4"]);
        assert_eq!(r.nodes[3].depth, None);
        let s = r.spectrum.unwrap();
        assert!(!s.all_real_parts_positive);
        assert!(s.min_real_part.unwrap().abs() < 1e-12);
    }

    #[test]
    fn components_of_a_chain_with_a_cycle() {
        // 1 ← 0, 2 ⇄ 3 (both listen to each other), 2 ← 1: components {1}, {2, 3}.
        let g = Digraph::from_edges(4, &[(1, 0), (2, 1), (2, 3), (3, 2)]).unwrap();
        let mut c = follower_components(&g, 0);
        c.sort();
        assert_eq!(c, vec![vec![1], vec![2, 3]]);
    }

    #[test]
    fn algebraic_connectivity_of_undirected_cycles_and_paths() {
        // Undirected cycle C_n: λ_k = 2 − 2cos(2πk/n); path P_n: λ₂ = 2 − 2cos(π/n).
        let both = |edges: &[(usize, usize)], n| {
            let e: Vec<_> = edges.iter().flat_map(|&(i, j)| [(i, j), (j, i)]).collect();
            Digraph::from_edges(n, &e).unwrap()
        };
        let n = 6;
        let cycle: Vec<_> = (0..n).map(|i| (i, (i + 1) % n)).collect();
        let l2 = lambda2(both(&cycle, n).laplacian(), n).unwrap();
        let want = 2.0 - 2.0 * (2.0 * std::f64::consts::PI / n as f64).cos();
        assert!((l2 - want).abs() < 1e-12, "{l2} vs {want}");
        let path: Vec<_> = (0..n - 1).map(|i| (i, i + 1)).collect();
        let l2 = lambda2(both(&path, n).laplacian(), n).unwrap();
        let want = 2.0 - 2.0 * (std::f64::consts::PI / n as f64).cos();
        assert!((l2 - want).abs() < 1e-12, "{l2} vs {want}");
        assert_eq!(lambda2(vec![0.0], 1), None);
    }

    #[test]
    fn large_graphs_omit_the_matrices_but_keep_the_spectrum() {
        let r = report(&Digraph::star(2001, 0));
        assert!(r.matrices.is_none());
        let s = r.spectrum.as_ref().unwrap();
        assert_eq!(s.count, 2000);
        assert!(s.pinned_eigenvalues.is_empty());
        assert_eq!(s.min_real_part, Some(1.0));
        assert_eq!(r.omitted.len(), 2, "{:?}", r.omitted);
        assert!(r.figure(&Digraph::star(2001, 0)).is_none());
    }

    #[test]
    fn json_shape() {
        let r = report(&Digraph::chain(3));
        let v = serde_json::to_value(&r).unwrap();
        for k in [
            "scenario",
            "robots",
            "edges",
            "leader",
            "directed",
            "reachability",
            "nodes",
            "matrices",
            "spectrum",
            "omitted",
        ] {
            assert!(v.get(k).is_some(), "missing {k}");
        }
        assert_eq!(v["nodes"][2]["listens_to"][0], "f1");
        assert_eq!(v["nodes"][0]["role"], "leader");
        assert_eq!(v["spectrum"]["pinned_eigenvalues"][0]["re"], 1.0);
        assert_eq!(v["matrices"]["laplacian"][1][0], -1.0);
    }

    #[test]
    fn the_paper_scenario_is_a_star_of_one() {
        let r = GraphReport::of_scenario(&Scenario::paper()).unwrap();
        assert_eq!(r.robots, 2);
        assert_eq!(r.edges, 1);
        assert_eq!(eig(&r), vec![(1.0, 0.0)]);
        assert!(r.human().contains("every follower hears the leader"));
    }

    #[test]
    fn figures_for_both_layouts() {
        for g in [Digraph::star(8, 0), Digraph::ring(8), Digraph::chain(4)] {
            let f = report(&g).figure(&g).unwrap();
            assert_eq!(f.panels.len(), 1);
            // One circle and one label per robot, one arrow per edge.
            let a = &f.panels[0].annotations;
            let circles = a
                .iter()
                .filter(|x| matches!(x, Annotation::Circle { .. }))
                .count();
            let arrows = a
                .iter()
                .filter(|x| matches!(x, Annotation::Arrow { .. }))
                .count();
            assert_eq!((circles, arrows), (g.len(), g.edge_count()));
        }
    }
}
