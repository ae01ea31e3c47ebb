//! Dinic's max-flow algorithm: the simple, independent oracle for the
//! Boykov–Kolmogorov solver in [`crate::vista::maxflow`].
//!
//! Builds an extended network with an explicit source node `n` and sink node `n + 1`
//! (t-links become ordinary arcs), then repeats: breadth-first level graph from the
//! source, blocking flow by depth-first search with per-node arc cursors (iterative, so
//! deep level graphs cannot overflow the stack). O(V² E) worst case.

use crate::vista::graph::GraphError;
use crate::vista::maxflow::FlowNetwork;

/// Dinic solver with reusable buffers.
#[derive(Debug, Clone, Default)]
pub struct Dinic {
    net: FlowNetwork,
    rcap: Vec<f64>,
    level: Vec<i32>,
    it: Vec<u32>,
    queue: Vec<u32>,
    stack: Vec<u32>,
}

impl Dinic {
    /// An empty solver.
    pub fn new() -> Self {
        Self::default()
    }

    /// Maximum flow through `net` using its terminal capacities.
    pub fn maxflow(&mut self, net: &FlowNetwork) -> f64 {
        let n = net.n();
        let ext = edges_of(net).chain((0..n).flat_map(move |i| {
            let s = net.source_cap(i);
            let t = net.sink_cap(i);
            let a = (s > 0.0).then_some((n as u32, i as u32, s, 0.0));
            let b = (t > 0.0).then_some((i as u32, n as u32 + 1, t, 0.0));
            a.into_iter().chain(b)
        }));
        self.net.fill(n + 2, ext);
        self.solve()
    }

    /// Minimum `s`–`t` cut (infinite t-links on `s` and `t`; the network's own terminal
    /// capacities are ignored). Returns the flow and the source side (`n` entries).
    pub fn min_cut(
        &mut self,
        net: &FlowNetwork,
        s: usize,
        t: usize,
    ) -> Result<(f64, Vec<bool>), GraphError> {
        let n = net.n();
        for (what, x) in [("source", s), ("sink", t)] {
            if x >= n {
                return Err(GraphError::NodeOutOfRange {
                    what: what.into(),
                    node: x,
                    n,
                });
            }
        }
        if s == t {
            return Err(GraphError::SameTerminal { node: s });
        }
        let ext = edges_of(net).chain([
            (n as u32, s as u32, f64::INFINITY, 0.0),
            (t as u32, n as u32 + 1, f64::INFINITY, 0.0),
        ]);
        self.net.fill(n + 2, ext);
        let f = self.solve();
        Ok((f, self.level[..n].iter().map(|&l| l >= 0).collect()))
    }

    fn bfs(&mut self, s: usize, t: usize) -> bool {
        let net = &self.net;
        self.level.clear();
        self.level.resize(net.n(), -1);
        self.queue.clear();
        self.level[s] = 0;
        self.queue.push(s as u32);
        let mut qi = 0;
        while qi < self.queue.len() {
            let u = self.queue[qi] as usize;
            qi += 1;
            for a in net.arcs(u) {
                let v = net.head(a);
                if self.rcap[a] > 0.0 && self.level[v] < 0 {
                    self.level[v] = self.level[u] + 1;
                    self.queue.push(v as u32);
                }
            }
        }
        self.level[t] >= 0
    }

    fn solve(&mut self) -> f64 {
        let n2 = self.net.n();
        let (s, t) = (n2 - 2, n2 - 1);
        self.rcap.clear();
        self.rcap
            .extend((0..self.net.num_arcs()).map(|a| self.net.cap(a)));
        let mut flow = 0.0;
        while self.bfs(s, t) {
            self.it.clear();
            self.it
                .extend((0..n2).map(|i| self.net.arcs(i).start as u32));
            // Blocking flow.
            'phase: loop {
                self.stack.clear();
                let mut u = s;
                loop {
                    if u == t {
                        let b = self
                            .stack
                            .iter()
                            .map(|&a| self.rcap[a as usize])
                            .fold(f64::INFINITY, f64::min);
                        for &a in &self.stack {
                            self.rcap[a as usize] -= b;
                            self.rcap[self.net.sister(a as usize)] += b;
                        }
                        flow += b;
                        break;
                    }
                    let end = self.net.arcs(u).end as u32;
                    let mut found = None;
                    while self.it[u] < end {
                        let a = self.it[u] as usize;
                        let v = self.net.head(a);
                        if self.rcap[a] > 0.0 && self.level[v] == self.level[u] + 1 {
                            found = Some(a);
                            break;
                        }
                        self.it[u] += 1;
                    }
                    match found {
                        Some(a) => {
                            self.stack.push(a as u32);
                            u = self.net.head(a);
                        }
                        None => {
                            // Dead end: remove u from the level graph and retreat.
                            self.level[u] = -1;
                            match self.stack.pop() {
                                Some(a) => u = self.net.head(self.net.sister(a as usize)),
                                None => break 'phase,
                            }
                        }
                    }
                }
            }
        }
        // Final levels (reachability from s) are left by the failed BFS.
        flow
    }
}

/// Each edge of `net` once, as `(u, v, cap_uv, cap_vu)`.
fn edges_of(net: &FlowNetwork) -> impl Iterator<Item = (u32, u32, f64, f64)> + Clone + '_ {
    (0..net.n()).flat_map(move |i| {
        net.arcs(i).filter_map(move |a| {
            let b = net.sister(a);
            (a < b).then(|| (i as u32, net.head(a) as u32, net.cap(a), net.cap(b)))
        })
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::vista::maxflow::FlowNetworkBuilder;

    #[test]
    fn textbook_network() {
        // CLRS figure 26.1: max flow 23. s = source t-links, t = sink t-links.
        let mut b = FlowNetworkBuilder::new(4);
        // v1..v4 = 0..3
        b.add_terminal(0, 16.0, 0.0).unwrap();
        b.add_terminal(1, 13.0, 0.0).unwrap();
        b.add_edge(0, 2, 12.0, 0.0).unwrap();
        b.add_edge(1, 0, 4.0, 0.0).unwrap();
        b.add_edge(2, 1, 9.0, 0.0).unwrap();
        b.add_edge(1, 3, 14.0, 0.0).unwrap();
        b.add_edge(3, 2, 7.0, 0.0).unwrap();
        b.add_terminal(2, 0.0, 20.0).unwrap();
        b.add_terminal(3, 0.0, 4.0).unwrap();
        let net = b.build();
        assert_eq!(Dinic::new().maxflow(&net), 23.0);
        let (f, side) = Dinic::new().min_cut(&net, 0, 3).unwrap();
        // Cuts with v1 and not v4: {v1} 12, {v1,v2} 26, {v1,v3} 9, {v1,v2,v3} 14.
        assert_eq!(f, 9.0);
        assert!(side[0] && !side[3]);
    }
}
