//! Mesh topology: connected components (union-find), boundary loops, and component sizes.

use std::collections::{HashMap, HashSet};

/// Vertex sets of the connected components of a triangle mesh (vertices sharing a triangle are connected),
/// ordered by their smallest vertex, each ascending. A vertex no triangle uses is a component of its own;
/// indices `>= n_vertices` are ignored.
pub fn connected_components(n_vertices: usize, triangles: &[[u32; 3]]) -> Vec<Vec<u32>> {
    let mut forest = DisjointSets::new(n_vertices);
    for t in triangles {
        if t.iter().all(|&v| (v as usize) < n_vertices) {
            forest.union(t[0] as usize, t[1] as usize);
            forest.union(t[0] as usize, t[2] as usize);
        }
    }
    let mut component_of_root = vec![u32::MAX; n_vertices];
    let mut components: Vec<Vec<u32>> = Vec::new();
    for v in 0..n_vertices {
        let root = forest.find(v);
        if component_of_root[root] == u32::MAX {
            component_of_root[root] = components.len() as u32;
            components.push(Vec::new());
        }
        components[component_of_root[root] as usize].push(v as u32);
    }
    components
}

/// Union-find with path halving and union by size.
pub(crate) struct DisjointSets {
    parent: Vec<u32>,
    size: Vec<u32>,
}

impl DisjointSets {
    pub(crate) fn new(n: usize) -> Self {
        Self { parent: (0..n as u32).collect(), size: vec![1; n] }
    }

    pub(crate) fn find(&mut self, mut v: usize) -> usize {
        while self.parent[v] as usize != v {
            let grandparent = self.parent[self.parent[v] as usize];
            self.parent[v] = grandparent;
            v = grandparent as usize;
        }
        v
    }

    pub(crate) fn union(&mut self, a: usize, b: usize) {
        let (mut a, mut b) = (self.find(a), self.find(b));
        if a == b {
            return;
        }
        if self.size[a] < self.size[b] {
            std::mem::swap(&mut a, &mut b);
        }
        self.parent[b] = a as u32;
        self.size[a] += self.size[b];
    }
}

/// For every vertex, the number of vertices of its connected component.
pub fn component_sizes(n_vertices: usize, triangles: &[[u32; 3]]) -> Vec<usize> {
    let mut size_of = vec![0usize; n_vertices];
    for c in connected_components(n_vertices, triangles) {
        for &v in &c {
            size_of[v as usize] = c.len();
        }
    }
    size_of
}

/// Boundary loops of a triangle mesh (edges used by one triangle), as vertex cycles.
pub fn boundary_loops(n_vertices: usize, triangles: &[[u32; 3]]) -> Vec<Vec<u32>> {
    let mut count: HashMap<(u32, u32), (u32, (u32, u32))> = HashMap::new();
    for t in triangles {
        for k in 0..3 {
            let (a, b) = (t[k], t[(k + 1) % 3]);
            let key = (a.min(b), a.max(b));
            let e = count.entry(key).or_insert((0, (a, b)));
            e.0 += 1;
        }
    }
    let mut next: HashMap<u32, u32> = HashMap::new();
    for (_, (c, (a, b))) in count {
        if c == 1 && (a as usize) < n_vertices && (b as usize) < n_vertices {
            next.insert(a, b);
        }
    }
    let mut loops = Vec::new();
    let mut seen = HashSet::new();
    let mut starts: Vec<u32> = next.keys().copied().collect();
    starts.sort_unstable();
    for start in starts {
        if seen.contains(&start) {
            continue;
        }
        let mut cycle = vec![start];
        seen.insert(start);
        let mut v = start;
        while let Some(&w) = next.get(&v) {
            if w == start || !seen.insert(w) || cycle.len() > n_vertices {
                break;
            }
            cycle.push(w);
            v = w;
        }
        if cycle.len() >= 3 {
            loops.push(cycle);
        }
    }
    loops
}
