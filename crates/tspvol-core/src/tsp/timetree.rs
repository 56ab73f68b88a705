//! The binary time tree over steps `[0, T - 1]`: a span `[a, b]` with `a < b` has the children
//! `[a, m]` and `[m + 1, b]`, `m = (a + b) / 2`. Spans are numbered in preorder (a span, then its
//! left subtree, then its right subtree), so the left child of span `i` is `i + 1`.

#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Span {
    pub a: u32,
    pub b: u32,
}

impl Span {
    pub fn is_leaf(&self) -> bool {
        self.a == self.b
    }

    /// Steps in the span (`b - a + 1`; a span is never empty).
    pub fn steps(&self) -> usize {
        (self.b - self.a + 1) as usize
    }

    pub fn contains(&self, t: usize) -> bool {
        self.a as usize <= t && t <= self.b as usize
    }

    pub fn mid(&self) -> u32 {
        (self.a + self.b) / 2
    }
}

pub struct TimeTree {
    spans: Vec<Span>,
    /// Index of the right child of each inner span (0 for a leaf).
    right: Vec<u32>,
}

impl TimeTree {
    pub fn new(steps: usize) -> TimeTree {
        assert!(steps >= 1);
        let mut tree = TimeTree { spans: Vec::with_capacity(2 * steps - 1), right: Vec::new() };
        tree.push(Span { a: 0, b: steps as u32 - 1 });
        tree
    }

    fn push(&mut self, span: Span) {
        let i = self.spans.len();
        self.spans.push(span);
        self.right.push(0);
        if !span.is_leaf() {
            let m = span.mid();
            self.push(Span { a: span.a, b: m });
            self.right[i] = self.spans.len() as u32;
            self.push(Span { a: m + 1, b: span.b });
        }
    }

    pub fn len(&self) -> usize {
        self.spans.len()
    }

    pub fn is_empty(&self) -> bool {
        self.spans.is_empty()
    }

    pub fn span(&self, i: usize) -> Span {
        self.spans[i]
    }

    pub fn spans(&self) -> &[Span] {
        &self.spans
    }

    pub fn children(&self, i: usize) -> Option<(usize, usize)> {
        (!self.spans[i].is_leaf()).then(|| (i + 1, self.right[i] as usize))
    }

    /// The child of inner span `i` that contains step `t`.
    pub fn child_containing(&self, i: usize, t: usize) -> usize {
        let (l, r) = self.children(i).expect("a leaf span has no children");
        if t <= self.spans[i].mid() as usize {
            l
        } else {
            r
        }
    }

    /// Index of the leaf span `[t, t]`.
    pub fn leaf_of(&self, t: usize) -> usize {
        let mut i = 0;
        while !self.spans[i].is_leaf() {
            i = self.child_containing(i, t);
        }
        i
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bisection_in_preorder() {
        let t = TimeTree::new(7);
        assert_eq!(t.len(), 13);
        let spans: Vec<(u32, u32)> = t.spans().iter().map(|s| (s.a, s.b)).collect();
        assert_eq!(
            spans,
            vec![
                (0, 6),
                (0, 3),
                (0, 1),
                (0, 0),
                (1, 1),
                (2, 3),
                (2, 2),
                (3, 3),
                (4, 6),
                (4, 5),
                (4, 4),
                (5, 5),
                (6, 6)
            ]
        );
        assert_eq!(t.children(0), Some((1, 8)));
        for s in 0..7 {
            assert_eq!(t.span(t.leaf_of(s)), Span { a: s as u32, b: s as u32 });
        }
        assert_eq!(TimeTree::new(1).len(), 1);
    }
}
