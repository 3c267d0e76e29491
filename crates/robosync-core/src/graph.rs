//! Directed coupling graphs (the paper's §2.2, docs/design.md §1).
//!
//! Node `i` *listens to* node `j` when `γ_ij = 1`: the edge `(i, j)` carries `j`'s state to `i`.
//! The in-degree `d_i = Σ_j γ_ij` counts whom `i` listens to; the Laplacian is
//! `L = D − Γ` with the in-degree matrix `D`, and the coupling matrix is `A = −L`.
//! Edges are stored as sorted in- and out-neighbour lists (CSR), so a star of 10⁶ robots costs
//! O(n) memory; dense matrices are built only on request, for small graphs.

use alloc::vec;
use alloc::vec::Vec;
use core::fmt;

/// Index of a robot in a scenario's robot list.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
#[repr(transparent)]
pub struct RobotIndex(pub usize);

/// Why an edge list does not make a graph.
#[derive(Clone, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum GraphError {
    /// An edge names a node outside `0..n`.
    UnknownNode {
        /// Position of the edge in the list.
        edge: usize,
        /// The node named.
        node: usize,
        /// Number of nodes.
        n: usize,
    },
    /// An edge from a node to itself.
    SelfLoop {
        /// Position of the edge in the list.
        edge: usize,
        /// The node.
        node: usize,
    },
    /// The same edge twice.
    Duplicate {
        /// Position of the second occurrence.
        edge: usize,
        /// Listener.
        from: usize,
        /// Sender.
        to: usize,
    },
}

impl fmt::Display for GraphError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            GraphError::UnknownNode { edge, node, n } => write!(
                f,
                "edge {edge} names robot {node}, but there are only {n} robots (0..{n})"
            ),
            GraphError::SelfLoop { edge, node } => {
                write!(f, "edge {edge} connects robot {node} to itself; remove it")
            }
            GraphError::Duplicate { edge, from, to } => {
                write!(
                    f,
                    "edge {edge} ({from} listens to {to}) is listed twice; remove one"
                )
            }
        }
    }
}

#[cfg(feature = "std")]
impl std::error::Error for GraphError {}

/// A directed graph on nodes `0..n` with unit edge weights.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Digraph {
    n: usize,
    in_offsets: Vec<usize>,
    in_nodes: Vec<usize>,
    out_offsets: Vec<usize>,
    out_nodes: Vec<usize>,
}

fn csr(n: usize, pairs: &[(usize, usize)]) -> (Vec<usize>, Vec<usize>) {
    let mut offsets = vec![0usize; n + 1];
    for &(a, _) in pairs {
        offsets[a + 1] += 1;
    }
    for i in 0..n {
        offsets[i + 1] += offsets[i];
    }
    let mut fill = offsets.clone();
    let mut nodes = vec![0usize; pairs.len()];
    for &(a, b) in pairs {
        nodes[fill[a]] = b;
        fill[a] += 1;
    }
    for i in 0..n {
        nodes[offsets[i]..offsets[i + 1]].sort_unstable();
    }
    (offsets, nodes)
}

impl Digraph {
    /// Builds the graph from `(listener, sender)` pairs.
    pub fn from_edges(n: usize, edges: &[(usize, usize)]) -> Result<Self, GraphError> {
        for (e, &(i, j)) in edges.iter().enumerate() {
            for node in [i, j] {
                if node >= n {
                    return Err(GraphError::UnknownNode { edge: e, node, n });
                }
            }
            if i == j {
                return Err(GraphError::SelfLoop { edge: e, node: i });
            }
        }
        let (in_offsets, in_nodes) = csr(n, edges);
        for i in 0..n {
            let list = &in_nodes[in_offsets[i]..in_offsets[i + 1]];
            if let Some(w) = list.windows(2).find(|w| w[0] == w[1]) {
                let edge = edges
                    .iter()
                    .rposition(|&e| e == (i, w[0]))
                    .unwrap_or_default();
                return Err(GraphError::Duplicate {
                    edge,
                    from: i,
                    to: w[0],
                });
            }
        }
        let flipped: Vec<(usize, usize)> = edges.iter().map(|&(i, j)| (j, i)).collect();
        let (out_offsets, out_nodes) = csr(n, &flipped);
        Ok(Digraph {
            n,
            in_offsets,
            in_nodes,
            out_offsets,
            out_nodes,
        })
    }

    /// Star: every other node listens to `center` (the paper's topology with `center` = leader).
    pub fn star(n: usize, center: usize) -> Self {
        let edges: Vec<_> = (0..n)
            .filter(|&i| i != center)
            .map(|i| (i, center))
            .collect();
        Self::from_valid(n, &edges)
    }

    /// Chain: node `i` listens to `i − 1` (node 0 is the head).
    pub fn chain(n: usize) -> Self {
        let edges: Vec<_> = (1..n).map(|i| (i, i - 1)).collect();
        Self::from_valid(n, &edges)
    }

    /// Directed ring: node `i` listens to `(i − 1) mod n`.
    pub fn ring(n: usize) -> Self {
        if n < 2 {
            return Self::from_valid(n, &[]);
        }
        let edges: Vec<_> = (0..n).map(|i| (i, (i + n - 1) % n)).collect();
        let mut edges = edges;
        edges.dedup();
        Self::from_valid(n, &edges)
    }

    /// Complete graph: every node listens to every other.
    pub fn complete(n: usize) -> Self {
        let edges: Vec<_> = (0..n)
            .flat_map(|i| (0..n).filter(move |&j| j != i).map(move |j| (i, j)))
            .collect();
        Self::from_valid(n, &edges)
    }

    fn from_valid(n: usize, edges: &[(usize, usize)]) -> Self {
        let (in_offsets, in_nodes) = csr(n, edges);
        let flipped: Vec<(usize, usize)> = edges.iter().map(|&(i, j)| (j, i)).collect();
        let (out_offsets, out_nodes) = csr(n, &flipped);
        Digraph {
            n,
            in_offsets,
            in_nodes,
            out_offsets,
            out_nodes,
        }
    }

    /// Number of nodes.
    pub fn len(&self) -> usize {
        self.n
    }

    /// True when the graph has no nodes.
    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    /// Number of edges.
    pub fn edge_count(&self) -> usize {
        self.in_nodes.len()
    }

    /// The edges as `(listener, sender)` pairs, sorted.
    pub fn edges(&self) -> impl Iterator<Item = (usize, usize)> + '_ {
        (0..self.n).flat_map(move |i| self.in_neighbors(i).iter().map(move |&j| (i, j)))
    }

    /// Whom node `i` listens to, sorted.
    pub fn in_neighbors(&self, i: usize) -> &[usize] {
        &self.in_nodes[self.in_offsets[i]..self.in_offsets[i + 1]]
    }

    /// Who listens to node `j`, sorted.
    pub fn out_neighbors(&self, j: usize) -> &[usize] {
        &self.out_nodes[self.out_offsets[j]..self.out_offsets[j + 1]]
    }

    /// `γ_ij`: 1 when `i` listens to `j`.
    pub fn adjacency(&self, i: usize, j: usize) -> f64 {
        if self.in_neighbors(i).binary_search(&j).is_ok() {
            1.0
        } else {
            0.0
        }
    }

    /// In-degree `d_i⁻` (the paper's (8) for directed graphs).
    pub fn in_degree(&self, i: usize) -> usize {
        self.in_offsets[i + 1] - self.in_offsets[i]
    }

    /// Out-degree `d_i⁺`.
    pub fn out_degree(&self, i: usize) -> usize {
        self.out_offsets[i + 1] - self.out_offsets[i]
    }

    /// True when `γ_ij = γ_ji` for all pairs (an undirected graph).
    pub fn is_symmetric(&self) -> bool {
        self.edges().all(|(i, j)| self.adjacency(j, i) == 1.0)
    }

    /// Dense adjacency Γ, row-major n×n.
    pub fn adjacency_matrix(&self) -> Vec<f64> {
        let mut m = vec![0.0; self.n * self.n];
        for (i, j) in self.edges() {
            m[i * self.n + j] = 1.0;
        }
        m
    }

    /// Dense Laplacian `L = D − Γ` (in-degree), row-major n×n. Its rows sum to zero.
    pub fn laplacian(&self) -> Vec<f64> {
        let mut m = self.adjacency_matrix();
        for v in m.iter_mut() {
            *v = -*v;
        }
        for i in 0..self.n {
            m[i * self.n + i] = self.in_degree(i) as f64;
        }
        m
    }

    /// Dense coupling matrix `A = −L` (the paper's (10)).
    pub fn coupling_matrix(&self) -> Vec<f64> {
        self.laplacian().into_iter().map(|v| -v).collect()
    }

    /// The leader-pinned matrix `L_f + G` of the followers (all nodes but `leader`, in order):
    /// `L_f` is the Laplacian of the follower-to-follower edges and `G = diag(g_i)` with
    /// `g_i = γ_{i,leader}`. Row-major (n−1)×(n−1). Its eigenvalues have positive real parts
    /// exactly when every follower is reachable from the leader.
    pub fn pinned_laplacian(&self, leader: usize) -> Vec<f64> {
        let followers: Vec<usize> = (0..self.n).filter(|&i| i != leader).collect();
        let m = followers.len();
        let pos = |node: usize| if node < leader { node } else { node - 1 };
        let mut out = vec![0.0; m * m];
        for (row, &i) in followers.iter().enumerate() {
            out[row * m + row] = self.in_degree(i) as f64;
            for &j in self.in_neighbors(i) {
                if j != leader {
                    out[row * m + pos(j)] -= 1.0;
                }
            }
        }
        out
    }

    /// Nodes that cannot be reached from `root` along sender → listener edges, sorted. Empty
    /// when the graph contains a spanning tree rooted at `root`.
    pub fn unreachable_from(&self, root: usize) -> Vec<usize> {
        let mut seen = vec![false; self.n];
        let mut stack = vec![root];
        seen[root] = true;
        while let Some(j) = stack.pop() {
            for &i in self.out_neighbors(j) {
                if !seen[i] {
                    seen[i] = true;
                    stack.push(i);
                }
            }
        }
        (0..self.n).filter(|&i| !seen[i]).collect()
    }

    /// Hop distance from `root` to every node (`None` when unreachable): the relay depth.
    pub fn depth_from(&self, root: usize) -> Vec<Option<usize>> {
        let mut depth = vec![None; self.n];
        let mut queue = alloc::collections::VecDeque::new();
        depth[root] = Some(0);
        queue.push_back(root);
        while let Some(j) = queue.pop_front() {
            let d = depth[j].unwrap_or(0);
            for &i in self.out_neighbors(j) {
                if depth[i].is_none() {
                    depth[i] = Some(d + 1);
                    queue.push_back(i);
                }
            }
        }
        depth
    }

    /// Strongly connected components of the subgraph induced by the nodes for which
    /// `keep` holds (edges sender → listener), by Kosaraju's algorithm without recursion.
    /// Each component's nodes are sorted; components come in topological order of the
    /// condensation (a component before those it reaches).
    pub fn strongly_connected_components(&self, keep: impl Fn(usize) -> bool) -> Vec<Vec<usize>> {
        let n = self.len();
        // Pass 1: finishing order along out-edges.
        let mut seen = vec![false; n];
        let mut order = Vec::with_capacity(n);
        for s in (0..n).filter(|&i| keep(i)) {
            if seen[s] {
                continue;
            }
            seen[s] = true;
            let mut stack = vec![(s, 0usize)];
            while let Some(&mut (v, ref mut k)) = stack.last_mut() {
                if let Some(&w) = self.out_neighbors(v).get(*k) {
                    *k += 1;
                    if keep(w) && !seen[w] {
                        seen[w] = true;
                        stack.push((w, 0));
                    }
                } else {
                    order.push(v);
                    stack.pop();
                }
            }
        }
        // Pass 2: reverse finishing order along in-edges.
        let mut comp = vec![usize::MAX; n];
        let mut out = Vec::new();
        for &s in order.iter().rev() {
            if comp[s] != usize::MAX {
                continue;
            }
            let id = out.len();
            let mut members = vec![s];
            comp[s] = id;
            let mut stack = vec![s];
            while let Some(v) = stack.pop() {
                for &w in self.in_neighbors(v) {
                    if keep(w) && comp[w] == usize::MAX {
                        comp[w] = id;
                        members.push(w);
                        stack.push(w);
                    }
                }
            }
            members.sort_unstable();
            out.push(members);
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn laplacian_rows_sum_to_zero_and_a_is_minus_l() {
        for g in [
            Digraph::star(5, 0),
            Digraph::chain(6),
            Digraph::ring(7),
            Digraph::complete(4),
        ] {
            let n = g.len();
            let l = g.laplacian();
            let a = g.coupling_matrix();
            for i in 0..n {
                let row: f64 = l[i * n..(i + 1) * n].iter().sum();
                assert_eq!(row, 0.0);
                for j in 0..n {
                    assert_eq!(a[i * n + j], -l[i * n + j]);
                }
            }
        }
    }

    #[test]
    fn degrees_of_a_star() {
        let g = Digraph::star(4, 0);
        assert_eq!(g.out_degree(0), 3);
        assert_eq!(g.in_degree(0), 0);
        for i in 1..4 {
            assert_eq!((g.in_degree(i), g.out_degree(i)), (1, 0));
            assert_eq!(g.adjacency(i, 0), 1.0);
            assert_eq!(g.adjacency(0, i), 0.0);
        }
    }

    #[test]
    fn components_of_a_chain_with_a_cycle() {
        // 0 → 1 → 2 ⇄ 3 → 4: {1}, {2, 3}, {4} among the followers, in topological order.
        let g = Digraph::from_edges(5, &[(1, 0), (2, 1), (3, 2), (2, 3), (4, 3)]).unwrap();
        assert_eq!(
            g.strongly_connected_components(|i| i != 0),
            vec![vec![1], vec![2, 3], vec![4]]
        );
        // A ring is one component; keeping every node includes the leader.
        assert_eq!(
            Digraph::ring(4).strongly_connected_components(|_| true),
            vec![vec![0, 1, 2, 3]]
        );
    }

    #[test]
    fn reachability_from_the_leader() {
        assert!(Digraph::chain(5).unreachable_from(0).is_empty());
        assert!(Digraph::star(5, 0).unreachable_from(0).is_empty());
        // 3 listens only to 4 and 4 only to 3: cut off from the leader.
        let g = Digraph::from_edges(5, &[(1, 0), (2, 1), (3, 4), (4, 3)]).unwrap();
        assert_eq!(g.unreachable_from(0), vec![3, 4]);
        assert_eq!(
            Digraph::chain(4).depth_from(0),
            vec![Some(0), Some(1), Some(2), Some(3)]
        );
    }

    #[test]
    fn pinned_laplacian_of_chain_is_lower_bidiagonal() {
        let m = Digraph::chain(4).pinned_laplacian(0);
        assert_eq!(m, vec![1.0, 0.0, 0.0, -1.0, 1.0, 0.0, 0.0, -1.0, 1.0]);
    }

    #[test]
    fn bad_edges_are_named() {
        assert_eq!(
            Digraph::from_edges(3, &[(1, 0), (2, 7)]),
            Err(GraphError::UnknownNode {
                edge: 1,
                node: 7,
                n: 3
            })
        );
        assert_eq!(
            Digraph::from_edges(3, &[(1, 1)]),
            Err(GraphError::SelfLoop { edge: 0, node: 1 })
        );
        assert_eq!(
            Digraph::from_edges(3, &[(1, 0), (2, 0), (1, 0)]),
            Err(GraphError::Duplicate {
                edge: 2,
                from: 1,
                to: 0
            })
        );
    }
}
