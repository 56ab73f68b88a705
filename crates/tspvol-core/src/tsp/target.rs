//! Choosing how to draw each part of the volume for a quality or a time target: a pure
//! function over a tree of nodes, each with its ways of being drawn (`Choice`: a predicted
//! error and a cost, both additive over the nodes drawn), that picks a cut through the tree
//! (every leaf covered by exactly one drawn node) and one choice per node of the cut.
//!
//! - `Target::Error(e)`: the cheapest cut found whose error is at most e (a quality target);
//! - `Target::Cost(c)`: the least error found at cost at most c (a time budget).
//!
//! The method is the Lagrangian one of rate-distortion optimisation over trees (Shoham and
//! Gersho 1988; Chou, Lookabaugh and Gray 1989): for a multiplier lambda, the cut that minimises
//! cost + lambda * error is found exactly bottom-up in one pass (each node keeps the better of
//! its own best choice and its children's best cuts); bisection on lambda finds the cut of the
//! lower convex hull of (cost, error) nearest the target; then a greedy pass spends what is left
//! of the budget on single choices, best ratio of error to cost first.

/// One way to draw a node.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Choice {
    pub error: f64,
    pub cost: f64,
}

/// Nodes 0..n, node 0 the root; a node's children come after it. `choices[n]` may be empty for
/// an inner node (it is then always refined); a leaf needs at least one.
pub struct Problem {
    pub children: Vec<Vec<usize>>,
    pub choices: Vec<Vec<Choice>>,
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Target {
    Error(f64),
    Cost(f64),
}

/// The chosen cut: (node, choice index) in depth-first order (children in the order given),
/// its totals, and whether it meets the target (when none does: the cut nearest to it, the
/// least error or the least cost).
#[derive(Clone, Debug, PartialEq)]
pub struct Picks {
    pub picks: Vec<(usize, usize)>,
    pub error: f64,
    pub cost: f64,
    pub met: bool,
}

/// The decision at each node for one lambda: `Some(choice)` or refine (None).
struct Solution {
    decision: Vec<Option<usize>>,
    error: f64,
    cost: f64,
}

impl Problem {
    fn check(&self) {
        assert_eq!(self.children.len(), self.choices.len());
        for (n, c) in self.children.iter().enumerate() {
            debug_assert!(c.iter().all(|&k| k > n), "children come after their parent");
            assert!(!c.is_empty() || !self.choices[n].is_empty(), "leaf {n} has no choice");
        }
    }

    /// The exact minimiser of cost + lambda * error over all cuts (ties: the smaller error).
    fn solve(&self, lambda: f64) -> Solution {
        let n = self.choices.len();
        // (objective, error, cost) of the best cut of each subtree.
        let mut best = vec![(0.0f64, 0.0f64, 0.0f64); n];
        let mut decision = vec![None; n];
        let better = |a: (f64, f64, f64), b: (f64, f64, f64)| a.0 < b.0 || (a.0 == b.0 && a.1 < b.1);
        for node in (0..n).rev() {
            let mut here = (f64::INFINITY, f64::INFINITY, f64::INFINITY);
            if !self.children[node].is_empty() {
                here = self.children[node]
                    .iter()
                    .fold((0.0, 0.0, 0.0), |acc, &c| (acc.0 + best[c].0, acc.1 + best[c].1, acc.2 + best[c].2));
            }
            for (i, ch) in self.choices[node].iter().enumerate() {
                let own = (ch.cost + lambda * ch.error, ch.error, ch.cost);
                if better(own, here) {
                    here = own;
                    decision[node] = Some(i);
                }
            }
            best[node] = here;
        }
        let (_, error, cost) = best[0];
        Solution { decision, error, cost }
    }

    fn picks(&self, decision: &[Option<usize>]) -> Vec<(usize, usize)> {
        let mut out = Vec::new();
        let mut stack = vec![0usize];
        while let Some(node) = stack.pop() {
            match decision[node] {
                Some(i) => out.push((node, i)),
                None => stack.extend(self.children[node].iter().rev()),
            }
        }
        out
    }
}

/// Lambdas from 1e-30 to 1e30 cover any ratio of error to cost units used here.
const LAMBDA_RANGE: [f64; 2] = [-30.0, 30.0];
const BISECTIONS: usize = 64;
/// Bisection stops when lambda is known to 0.1% (log10 to 4e-4): nearer cuts differ in a few
/// nodes, which the greedy pass then settles.
const LAMBDA_PRECISION: f64 = 4e-4;

/// Picks a cut and choices for `target` (see the module's comment).
pub fn choose(problem: &Problem, target: Target) -> Picks {
    problem.check();
    let lambda = |x: f64| 10f64.powf(x);
    let cheapest = problem.solve(lambda(LAMBDA_RANGE[0]));
    let finest = problem.solve(lambda(LAMBDA_RANGE[1]));
    let fits = |s: &Solution| match target {
        Target::Error(e) => s.error <= e,
        Target::Cost(c) => s.cost <= c,
    };
    // The feasible end of the bracket and the infeasible one, in log10 lambda.
    let (mut ok, mut bad, mut best) = match target {
        Target::Error(_) if fits(&cheapest) => (LAMBDA_RANGE[0], LAMBDA_RANGE[0], cheapest),
        Target::Error(_) if !fits(&finest) => return finish(problem, finest, target, false),
        Target::Error(_) => (LAMBDA_RANGE[1], LAMBDA_RANGE[0], finest),
        Target::Cost(_) if !fits(&cheapest) => return finish(problem, cheapest, target, false),
        Target::Cost(_) if fits(&finest) => (LAMBDA_RANGE[1], LAMBDA_RANGE[1], finest),
        Target::Cost(_) => (LAMBDA_RANGE[0], LAMBDA_RANGE[1], cheapest),
    };
    for _ in 0..BISECTIONS {
        if (ok - bad).abs() < LAMBDA_PRECISION {
            break;
        }
        let mid = 0.5 * (ok + bad);
        let s = problem.solve(lambda(mid));
        if fits(&s) {
            ok = mid;
            best = s;
        } else {
            bad = mid;
        }
    }
    finish(problem, best, target, true)
}

/// The greedy pass: single changes of choice at the picked nodes that fit in what the target
/// leaves, the best ratio first, until none fits.
fn finish(problem: &Problem, mut s: Solution, target: Target, met: bool) -> Picks {
    if met {
        let picks = problem.picks(&s.decision);
        // Each move: (ratio, node, choice); for an error target moves save cost, for a cost
        // target they lower the error.
        let mut moves: Vec<(f64, usize, usize)> = Vec::new();
        for &(node, current) in &picks {
            let now = problem.choices[node][current];
            for (i, ch) in problem.choices[node].iter().enumerate() {
                let (de, dc) = (ch.error - now.error, ch.cost - now.cost);
                let ratio = match target {
                    Target::Error(_) if dc < 0.0 => -dc / de.max(1e-300),
                    Target::Cost(_) if de < 0.0 => -de / dc.max(1e-300),
                    _ => continue,
                };
                moves.push((ratio, node, i));
            }
        }
        moves.sort_by(|a, b| b.0.total_cmp(&a.0));
        for (_, node, i) in moves {
            let now = problem.choices[node][s.decision[node].expect("a picked node")];
            let ch = problem.choices[node][i];
            let (error, cost) = (s.error + ch.error - now.error, s.cost + ch.cost - now.cost);
            let (fits, gains) = match target {
                Target::Error(e) => (error <= e, cost < s.cost),
                Target::Cost(c) => (cost <= c, error < s.error),
            };
            if fits && gains {
                s.decision[node] = Some(i);
                s.error = error;
                s.cost = cost;
            }
        }
    }
    let picks = problem.picks(&s.decision);
    let (error, cost) = picks.iter().fold((0.0, 0.0), |(e, c), &(n, i)| {
        let ch = problem.choices[n][i];
        (e + ch.error, c + ch.cost)
    });
    Picks { picks, error, cost, met }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A small random tree: a root with 2-3 children, each a leaf or with 2 leaf children.
    fn random_problem(seed: u64) -> Problem {
        let mut state = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        let mut next = move || {
            state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((state >> 33) as f64) / (1u64 << 31) as f64
        };
        let mut children = vec![Vec::new()];
        let mut choices: Vec<Vec<Choice>> = vec![Vec::new()];
        let add = |children: &mut Vec<Vec<usize>>,
                   choices: &mut Vec<Vec<Choice>>,
                   parent: usize,
                   next: &mut dyn FnMut() -> f64| {
            let id = children.len();
            children.push(Vec::new());
            let k = 1 + (next() * 3.0) as usize;
            choices.push(
                (0..k).map(|_| Choice { error: (next() * 10.0).floor(), cost: (next() * 10.0).floor() }).collect(),
            );
            children[parent].push(id);
            id
        };
        let top = 2 + (next() * 2.0) as usize;
        for _ in 0..top {
            let c = add(&mut children, &mut choices, 0, &mut next);
            if next() < 0.5 {
                add(&mut children, &mut choices, c, &mut next);
                add(&mut children, &mut choices, c, &mut next);
            }
        }
        if next() < 0.5 {
            choices[0] = vec![Choice { error: 30.0 * next(), cost: 2.0 * next() }];
        }
        Problem { children, choices }
    }

    /// Every cut with every assignment of choices: (picks, error, cost).
    fn all_cuts(p: &Problem, node: usize) -> Vec<(Vec<(usize, usize)>, f64, f64)> {
        let mut out: Vec<(Vec<(usize, usize)>, f64, f64)> =
            p.choices[node].iter().enumerate().map(|(i, c)| (vec![(node, i)], c.error, c.cost)).collect();
        if !p.children[node].is_empty() {
            let mut combos = vec![(Vec::new(), 0.0, 0.0)];
            for &c in &p.children[node] {
                let sub = all_cuts(p, c);
                combos = combos
                    .into_iter()
                    .flat_map(|(picks, e, k): (Vec<(usize, usize)>, f64, f64)| {
                        sub.iter().map(move |(sp, se, sk)| ([picks.clone(), sp.clone()].concat(), e + se, k + sk))
                    })
                    .collect();
            }
            out.extend(combos);
        }
        out
    }

    #[test]
    fn meets_the_target_and_is_never_worse_than_the_best_hull_cut() {
        for seed in 0..300 {
            let p = random_problem(seed);
            let cuts = all_cuts(&p, 0);
            // Cuts on the lower convex hull: minimisers of cost + lambda * error for some lambda.
            let hull: Vec<&(Vec<(usize, usize)>, f64, f64)> = (-40..=40)
                .map(|i| 10f64.powf(i as f64 / 10.0))
                .map(|l| cuts.iter().min_by(|a, b| (a.2 + l * a.1).total_cmp(&(b.2 + l * b.1))).unwrap())
                .collect();
            for budget in [0.0, 3.0, 7.0, 12.0, 20.0, 40.0] {
                let got = choose(&p, Target::Error(budget));
                let feasible = cuts.iter().any(|c| c.1 <= budget);
                assert_eq!(got.met, feasible, "seed {seed} error budget {budget}");
                if feasible {
                    assert!(got.error <= budget);
                    let hull_best = hull.iter().filter(|c| c.1 <= budget).map(|c| c.2).fold(f64::INFINITY, f64::min);
                    assert!(got.cost <= hull_best + 1e-9, "seed {seed}: cost {} > hull {hull_best}", got.cost);
                } else {
                    let least = cuts.iter().map(|c| c.1).fold(f64::INFINITY, f64::min);
                    assert_eq!(got.error, least);
                }
                let got = choose(&p, Target::Cost(budget));
                let feasible = cuts.iter().any(|c| c.2 <= budget);
                assert_eq!(got.met, feasible, "seed {seed} cost budget {budget}");
                if feasible {
                    assert!(got.cost <= budget);
                    let hull_best = hull.iter().filter(|c| c.2 <= budget).map(|c| c.1).fold(f64::INFINITY, f64::min);
                    assert!(got.error <= hull_best + 1e-9, "seed {seed}: error {} > hull {hull_best}", got.error);
                }
                // The picks are a cut: every leaf under exactly one picked node.
                let mut covered = vec![0; p.children.len()];
                fn mark(p: &Problem, n: usize, covered: &mut [i32]) {
                    covered[n] += 1;
                    for &c in &p.children[n] {
                        mark(p, c, covered);
                    }
                }
                for &(n, i) in &got.picks {
                    assert!(i < p.choices[n].len());
                    mark(&p, n, &mut covered);
                }
                for (n, c) in p.children.iter().enumerate() {
                    if c.is_empty() {
                        assert_eq!(covered[n], 1, "seed {seed}: leaf {n}");
                    }
                }
            }
        }
    }

    #[test]
    fn a_worked_example() {
        // Root (no choice of its own) over two leaves: leaf 1 is cheap to approximate, leaf 2 not.
        let p = Problem {
            children: vec![vec![1, 2], vec![], vec![]],
            choices: vec![
                vec![],
                vec![Choice { error: 0.0, cost: 10.0 }, Choice { error: 1.0, cost: 1.0 }],
                vec![Choice { error: 0.0, cost: 10.0 }, Choice { error: 5.0, cost: 9.0 }],
            ],
        };
        let exact = choose(&p, Target::Error(0.0));
        assert_eq!((exact.picks, exact.cost), (vec![(1, 0), (2, 0)], 20.0));
        let loose = choose(&p, Target::Error(1.5));
        assert_eq!((loose.picks, loose.cost, loose.error), (vec![(1, 1), (2, 0)], 11.0, 1.0));
        let budget = choose(&p, Target::Cost(12.0));
        assert_eq!((budget.picks, budget.error), (vec![(1, 1), (2, 0)], 1.0));
        let tight = choose(&p, Target::Cost(5.0));
        assert!(!tight.met);
        assert_eq!(tight.cost, 10.0);
    }
}
