//! The max-flow test oracle: `pathfinding`'s Edmonds–Karp (a dev-dependency, so the
//! oracle the Boykov–Kolmogorov solver of [`crate::vista::maxflow`] is checked against is
//! not vigil's own code). Test builds only.
//!
//! The network is handed over as an explicit directed graph with a source node `n` and a
//! sink node `n + 1` (t-links become ordinary arcs); capacities are `f64` wrapped in
//! [`OrderedFloat`] (Edmonds–Karp needs an ordered capacity type).

use crate::vista::graph::GraphError;
use crate::vista::maxflow::FlowNetwork;
use ordered_float::OrderedFloat;
use pathfinding::directed::edmonds_karp::{edmonds_karp_sparse, EKFlows};

type Cap = OrderedFloat<f64>;

/// Edmonds–Karp over `n + 2` nodes and the arcs `(u, v, cap)`; the flow and the nodes
/// reachable from the source in the residual graph (the source side of a minimum cut).
fn solve(n: usize, arcs: Vec<(usize, usize, f64)>) -> (f64, Vec<bool>) {
    let (s, t) = (n, n + 1);
    let nodes: Vec<usize> = (0..n + 2).collect();
    // parallel arcs add up (Edmonds–Karp takes one capacity per ordered pair)
    let mut residual: std::collections::BTreeMap<(usize, usize), f64> = Default::default();
    for &(u, v, c) in arcs.iter().filter(|a| a.0 != a.1) {
        *residual.entry((u, v)).or_default() += c;
    }
    let caps = residual
        .iter()
        .filter(|(_, c)| **c > 0.0)
        .map(|(&uv, &c)| (uv, OrderedFloat(c)));
    let (flows, total, _cut): EKFlows<usize, Cap> = edmonds_karp_sparse(&nodes, &s, &t, caps);
    // residual capacities: cap − flow forward, + flow backward
    for ((u, v), f) in flows {
        *residual.entry((u, v)).or_default() -= f.0;
        *residual.entry((v, u)).or_default() += f.0;
    }
    let mut adj = vec![Vec::new(); n + 2];
    for (&(u, v), &r) in &residual {
        if r > 1e-12 * (1.0 + r.abs()) {
            adj[u].push(v);
        }
    }
    let mut seen = vec![false; n + 2];
    let mut stack = vec![s];
    seen[s] = true;
    while let Some(u) = stack.pop() {
        for &v in &adj[u] {
            if !seen[v] {
                seen[v] = true;
                stack.push(v);
            }
        }
    }
    seen.truncate(n);
    (total.0, seen)
}

/// Every arc of `net` (both directions of each edge) as `(u, v, cap)`.
fn arcs_of(net: &FlowNetwork) -> Vec<(usize, usize, f64)> {
    (0..net.n())
        .flat_map(|i| net.arcs(i).map(move |a| (i, net.head(a), net.cap(a))))
        .collect()
}

/// Maximum flow through `net` using its terminal capacities.
pub fn maxflow(net: &FlowNetwork) -> f64 {
    let n = net.n();
    let mut arcs = arcs_of(net);
    for i in 0..n {
        arcs.push((n, i, net.source_cap(i)));
        arcs.push((i, n + 1, net.sink_cap(i)));
    }
    solve(n, arcs).0
}

/// Minimum `s`–`t` cut (infinite t-links on `s` and `t`; the network's own terminal
/// capacities are ignored): the flow and the source side (`n` entries).
pub(crate) fn min_cut(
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
    let mut arcs = arcs_of(net);
    // "infinite": more than every finite capacity together
    let big = 1.0 + 2.0 * arcs.iter().map(|a| a.2).sum::<f64>();
    arcs.push((n, s, big));
    arcs.push((t, n + 1, big));
    Ok(solve(n, arcs))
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
        assert_eq!(maxflow(&net), 23.0);
        let (f, side) = min_cut(&net, 0, 3).unwrap();
        // Cuts with v1 and not v4: {v1} 12, {v1,v2} 26, {v1,v3} 9, {v1,v2,v3} 14.
        assert_eq!(f, 9.0);
        assert!(side[0] && side[2] && !side[1] && !side[3], "{side:?}");
    }

    #[test]
    fn parallel_edges_add_up() {
        let mut b = FlowNetworkBuilder::new(2);
        b.add_terminal(0, 10.0, 0.0).unwrap();
        b.add_terminal(1, 0.0, 10.0).unwrap();
        b.add_edge(0, 1, 2.0, 0.0).unwrap();
        b.add_edge(0, 1, 3.0, 1.0).unwrap();
        b.add_edge(1, 0, 1.5, 0.0).unwrap();
        assert_eq!(maxflow(&b.build()), 5.0);
    }
}
