//! Broad phase: a bounding-volume hierarchy over the obstacles' boxes, built once, queried
//! without allocation (median splits, at most four obstacles per leaf).

use nalgebra::Vector3;
use pbt_scene::Aabb;

type V3 = Vector3<f64>;

const LEAF: usize = 4;
/// Deep enough for any tree of median splits over up to 2^60 obstacles.
const STACK: usize = 64;

#[derive(Debug, Clone)]
struct Node {
    bounds: Aabb,
    /// Leaf: the first of `count` entries of `items`. Inner: index of the right child (the
    /// left child follows the node).
    start: u32,
    count: u32,
}

/// A static tree over item boxes.
#[derive(Debug, Clone, Default)]
pub(crate) struct Bvh {
    nodes: Vec<Node>,
    items: Vec<u32>,
}

impl Bvh {
    pub(crate) fn new(boxes: &[Aabb]) -> Self {
        let mut bvh = Bvh {
            nodes: Vec::with_capacity(2 * boxes.len() / LEAF + 2),
            items: (0..boxes.len() as u32).collect(),
        };
        if !boxes.is_empty() {
            bvh.build(boxes, 0, boxes.len());
        }
        bvh
    }

    fn build(&mut self, boxes: &[Aabb], start: usize, end: usize) -> usize {
        let items = &mut self.items[start..end];
        let bounds = items
            .iter()
            .map(|&i| boxes[i as usize])
            .reduce(|a, b| a.union(&b))
            .unwrap_or(Aabb::new([0.0; 3], [0.0; 3]));
        let node = self.nodes.len();
        if end - start <= LEAF {
            self.nodes.push(Node {
                bounds,
                start: start as u32,
                count: (end - start) as u32,
            });
            return node;
        }
        let centre = |i: u32| boxes[i as usize].lo + boxes[i as usize].hi;
        let spread = items.iter().map(|&i| centre(i)).fold(
            (V3::repeat(f64::INFINITY), V3::repeat(f64::NEG_INFINITY)),
            |(lo, hi), c| (lo.inf(&c), hi.sup(&c)),
        );
        let axis = (spread.1 - spread.0).imax();
        let mid = (end - start) / 2;
        items.select_nth_unstable_by(mid, |&a, &b| centre(a)[axis].total_cmp(&centre(b)[axis]));
        self.nodes.push(Node {
            bounds,
            start: 0,
            count: 0,
        });
        self.build(boxes, start, start + mid);
        let right = self.build(boxes, start + mid, end);
        self.nodes[node].start = right as u32;
        node
    }

    /// Calls `visit` with every item whose box the test accepts, skipping subtrees whose box
    /// it rejects; `visit` returning true stops the walk (and `walk` returns true).
    #[inline]
    pub(crate) fn walk(
        &self,
        mut accept: impl FnMut(&Aabb) -> bool,
        mut visit: impl FnMut(usize) -> bool,
        item_bounds: impl Fn(usize) -> Aabb,
    ) -> bool {
        if self.nodes.is_empty() {
            return false;
        }
        let mut stack = [0u32; STACK];
        let mut top = 1;
        while top > 0 {
            top -= 1;
            let index = stack[top];
            let node = &self.nodes[index as usize];
            if !accept(&node.bounds) {
                continue;
            }
            if node.count > 0 {
                let s = node.start as usize;
                for &item in &self.items[s..s + node.count as usize] {
                    let item = item as usize;
                    if accept(&item_bounds(item)) && visit(item) {
                        return true;
                    }
                }
            } else {
                stack[top] = node.start;
                stack[top + 1] = index + 1;
                top += 2;
            }
        }
        false
    }
}

/// Whether two closed boxes overlap.
#[inline]
pub(crate) fn overlap(a: &Aabb, b: &Aabb) -> bool {
    (0..3).all(|i| a.lo[i] <= b.hi[i] && b.lo[i] <= a.hi[i])
}

/// Distance between two boxes (0 when they overlap): a lower bound for anything inside them.
#[inline]
pub(crate) fn box_gap(a: &Aabb, b: &Aabb) -> f64 {
    let mut sq = 0.0;
    for i in 0..3 {
        let g = (a.lo[i] - b.hi[i]).max(b.lo[i] - a.hi[i]).max(0.0);
        sq += g * g;
    }
    sq.sqrt()
}
