//! The schedule of a run, computed once from its graph and shared by the multi-process
//! supervisor ([`crate::cycles`]), the node loop and the in-process executor: the period,
//! the deadline, the run's length, who the tick wakes, who wakes whom, and the data-flow
//! order in which the nodes of a cycle run. How the cycles are paced (wall clock or
//! lockstep) is the other half, [`crate::pacing`].

use crate::error::RunError;
use crate::graph::Graph;

/// When cycles start and who runs in them, from the graph (SI units, times in ns).
#[derive(Debug, Clone, PartialEq)]
pub struct Schedule {
    /// Cycle period T, ns.
    pub period_ns: u64,
    /// Deadline D after each cycle start, ns.
    pub deadline_ns: u64,
    /// Run length in cycles (`None`: until stopped).
    pub cycles: Option<u64>,
    /// Per node (index): woken by the tick. Drivers are, and nodes none of whose inputs
    /// needs a frame of this cycle; a node that does is woken by its producer (and then
    /// finds the tick too), and recorders never are (they are driven by the cycle report
    /// or poll).
    pub woken_by_tick: Vec<bool>,
    /// Per node: a recorder.
    pub recorder: Vec<bool>,
    /// Per node: the nodes its frames wake (its consumers, recorders left out), ascending.
    pub wakes: Vec<Vec<usize>>,
    /// The order in which the nodes of a cycle compute: producers before consumers over
    /// the connections of the same cycle (not `delay: 1`, not a driver's sampled outputs);
    /// among nodes free to go, the lower index first.
    pub order: Vec<usize>,
}

impl Schedule {
    /// The schedule of `graph`. Fails only for a loop without a delay (which a checked
    /// graph does not have).
    pub fn of(graph: &Graph) -> Result<Schedule, RunError> {
        let nodes = &graph.nodes;
        let woken_by_tick = nodes
            .iter()
            .map(|n| {
                !n.is_recorder()
                    && (n.is_driver()
                        || n.inputs
                            .iter()
                            .all(|i| i.source.as_ref().is_none_or(|s| s.delay > 0)))
            })
            .collect();
        let wakes = nodes
            .iter()
            .map(|n| {
                let mut c: Vec<usize> = n
                    .outputs
                    .iter()
                    .flat_map(|o| o.consumers.iter().copied())
                    .filter(|&c| !nodes[c].is_recorder())
                    .collect();
                c.sort_unstable();
                c.dedup();
                c
            })
            .collect();
        Ok(Schedule {
            period_ns: graph.period_ns(),
            deadline_ns: graph.deadline_ns(),
            cycles: graph.cycles(),
            woken_by_tick,
            recorder: nodes.iter().map(|n| n.is_recorder()).collect(),
            wakes,
            order: order(graph)?,
        })
    }

    /// Model time of cycle `k`, ns: k·T.
    pub fn t_ns(&self, k: u64) -> u64 {
        k * self.period_ns
    }

    /// Whether cycle `k` is past the run's end.
    pub fn is_past_end(&self, k: u64) -> bool {
        self.cycles.is_some_and(|t| k >= t)
    }

    /// Whether the run has recorders.
    pub fn has_recorders(&self) -> bool {
        self.recorder.iter().any(|&r| r)
    }
}

/// Producers before consumers over the connections of this cycle; Kahn's algorithm, the
/// lowest index first among the nodes that are free to go.
fn order(graph: &Graph) -> Result<Vec<usize>, RunError> {
    let n = graph.nodes.len();
    let mut indegree = vec![0usize; n];
    let mut edges = vec![Vec::new(); n];
    for c in &graph.nodes {
        for i in &c.inputs {
            if let Some(s) = &i.source {
                let sampled = graph.nodes[s.node]
                    .outputs
                    .iter()
                    .any(|o| o.name == s.port && o.sampled);
                if s.delay == 0 && !sampled && !c.is_recorder() {
                    edges[s.node].push(c.index);
                    indegree[c.index] += 1;
                }
            }
        }
    }
    let mut ready: Vec<usize> = (0..n).filter(|&i| indegree[i] == 0).collect();
    ready.reverse();
    let mut out = Vec::new();
    while let Some(v) = ready.pop() {
        out.push(v);
        let mut next: Vec<usize> = Vec::new();
        for &w in &edges[v] {
            indegree[w] -= 1;
            if indegree[w] == 0 {
                next.push(w);
            }
        }
        next.sort_unstable_by(|a, b| b.cmp(a));
        ready.extend(next);
    }
    if out.len() != n {
        return Err(RunError::BadInput(
            "the graph has a loop without a delay".into(),
        ));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn graph(text: &str) -> Graph {
        let kinds = crate::kind::Registry::new();
        let file = std::env::temp_dir().join("schedule-test.ron");
        Graph::from_source(&file, text, &Default::default(), &kinds)
            .unwrap_or_else(|e| panic!("{e}"))
    }

    /// Two programs in a chain and a recorder, at 500 Hz with a 1.6 ms deadline.
    const CHAIN: &str = r#"Graph(
        rate_hz: 500.0,
        deadline: 0.0016,
        mode: Lockstep,
        duration: 0.1,
        nodes: {
            "src": Exec(program: "true", driver: true, outputs: {"out": ["x"]}, inputs: {"in": ["y"]}),
            "mid": Exec(program: "true", inputs: {"in": ["x"]}, outputs: {"out": ["y"]}),
            "rec": Recorder(path: "r.csv"),
        },
        connections: [
            (from: "src.out", to: "mid.in"),
            (from: "mid.out", to: "src.in"),
        ],
        record: (ports: ["src.out", "mid.out"]),
    )"#;

    #[test]
    fn timing_comes_from_the_graph() {
        let s = Schedule::of(&graph(CHAIN)).unwrap();
        assert_eq!(s.period_ns, 2_000_000);
        assert_eq!(s.deadline_ns, 1_600_000);
        assert_eq!(s.cycles, Some(50));
        assert_eq!(s.t_ns(7), 14_000_000);
        assert!(!s.is_past_end(49) && s.is_past_end(50));
        assert!(s.has_recorders());
    }

    #[test]
    fn the_tick_wakes_drivers_and_data_wakes_consumers() {
        let g = graph(CHAIN);
        let s = Schedule::of(&g).unwrap();
        let at = |name: &str| g.node(name).unwrap().index;
        let (src, mid, rec) = (at("src"), at("mid"), at("rec"));
        assert!(s.woken_by_tick[src], "a driver is woken by the tick");
        assert!(
            !s.woken_by_tick[mid],
            "`mid` waits for this cycle's frame of `src`"
        );
        assert!(
            !s.woken_by_tick[rec],
            "recorders are never woken by the tick"
        );
        assert_eq!(s.wakes[src], vec![mid], "recorders are not woken by data");
        assert_eq!(s.wakes[mid], vec![src]);
        assert!(s.recorder[rec] && !s.recorder[src]);
    }

    #[test]
    fn the_order_puts_producers_first() {
        let g = graph(CHAIN);
        let s = Schedule::of(&g).unwrap();
        let pos = |name: &str| {
            let i = g.node(name).unwrap().index;
            s.order.iter().position(|&x| x == i).unwrap()
        };
        assert_eq!(s.order.len(), 3);
        // `src` is a driver: its outputs are sampled at the cycle start, so `mid` does not
        // wait for `src` to compute; `src` actuates with `mid`'s frame of this cycle.
        assert!(pos("mid") < pos("src"));
    }
}
