//! The scratch space of a best-first search over cells, shared by the
//! guide searches (`guidance`'s fewest-meetings paths, `flow`'s
//! traffic-weighted A*): open nodes in a heap, each node's cell, parent and
//! payload, and closed cells marked by an epoch stamp, so that nothing is
//! cleared between searches.

use crate::core::Cell;
use std::collections::BinaryHeap;

/// A node: its cell, the node it was reached from (`u32::MAX` at the
/// start) and what the search keeps about the way there.
pub struct Node<T> {
    pub cell: Cell,
    pub parent: u32,
    pub data: T,
}

/// `K` is an open node's rank (lowest first; it carries the node's id),
/// `T` each node's payload.
pub struct CellSearch<T, K> {
    stamp: Vec<u32>,
    epoch: u32,
    nodes: Vec<Node<T>>,
    open: BinaryHeap<std::cmp::Reverse<K>>,
}

impl<T, K: Ord> CellSearch<T, K> {
    pub fn new(cells: usize) -> Self {
        CellSearch { stamp: vec![0; cells], epoch: 0, nodes: Vec::new(), open: BinaryHeap::new() }
    }

    /// A new search from `start` (node 0), ranked `key(0)`.
    pub fn begin(&mut self, start: Cell, data: T, key: impl FnOnce(u32) -> K) {
        self.epoch += 1;
        self.nodes.clear();
        self.open.clear();
        self.push(start, u32::MAX, data, key);
    }

    /// Adds a node reached from `parent`, ranked `key(its id)`.
    pub fn push(&mut self, cell: Cell, parent: u32, data: T, key: impl FnOnce(u32) -> K) {
        let id = self.nodes.len() as u32;
        self.nodes.push(Node { cell, parent, data });
        self.open.push(std::cmp::Reverse(key(id)));
    }

    /// The lowest-ranked open node's rank.
    pub fn pop(&mut self) -> Option<K> {
        self.open.pop().map(|std::cmp::Reverse(k)| k)
    }

    pub fn node(&self, id: u32) -> &Node<T> {
        &self.nodes[id as usize]
    }

    pub fn is_closed(&self, cell: Cell) -> bool {
        self.stamp[cell.index()] == self.epoch
    }

    /// Closes `cell`; false when it already was (a node popped again).
    pub fn close(&mut self, cell: Cell) -> bool {
        let stamp = &mut self.stamp[cell.index()];
        let fresh = *stamp != self.epoch;
        *stamp = self.epoch;
        fresh
    }

    /// The path from the start to node `id`, by following each node's parent.
    pub fn walk_back(&self, mut id: u32) -> Vec<Cell> {
        let mut path = Vec::new();
        while id != u32::MAX {
            let node = &self.nodes[id as usize];
            path.push(node.cell);
            id = node.parent;
        }
        path.reverse();
        path
    }
}
