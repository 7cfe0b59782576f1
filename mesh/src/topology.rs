//! Edge connectivity of triangle soups: boundary, non-manifold and
//! orientation queries, boundary loops, components.
//!
//! Built by sorting the 3·F directed half-edges once (no hash maps), which
//! keeps it fast on million-triangle surfaces.

/// Every undirected edge of a triangle list and the face corners using it.
pub struct EdgeMap {
    /// Sorted vertex pair of each edge.
    pub edges: Vec<[u32; 2]>,
    /// `uses[starts[e]..starts[e+1]]` are the half-edges `3·face + k` on edge
    /// `e` (half-edge k of a face runs from corner k to corner k+1).
    pub starts: Vec<u32>,
    pub uses: Vec<u32>,
    /// Edge index of each half-edge `3·face + k`.
    pub edge_of: Vec<u32>,
}

impl EdgeMap {
    pub fn build(triangles: &[[u32; 3]]) -> EdgeMap {
        let mut half: Vec<(u64, u32)> = Vec::with_capacity(triangles.len() * 3);
        for (f, t) in triangles.iter().enumerate() {
            for k in 0..3 {
                let (a, b) = (t[k], t[(k + 1) % 3]);
                let (lo, hi) = if a < b { (a, b) } else { (b, a) };
                half.push((((lo as u64) << 32) | hi as u64, (3 * f + k) as u32));
            }
        }
        half.sort_unstable();
        let mut edges = Vec::with_capacity(half.len() / 2 + 1);
        let mut starts = Vec::with_capacity(half.len() / 2 + 2);
        let mut uses = Vec::with_capacity(half.len());
        let mut edge_of = vec![0u32; half.len()];
        let mut i = 0;
        while i < half.len() {
            let key = half[i].0;
            starts.push(uses.len() as u32);
            let e = edges.len() as u32;
            edges.push([(key >> 32) as u32, key as u32]);
            while i < half.len() && half[i].0 == key {
                uses.push(half[i].1);
                edge_of[half[i].1 as usize] = e;
                i += 1;
            }
        }
        starts.push(uses.len() as u32);
        EdgeMap {
            edges,
            starts,
            uses,
            edge_of,
        }
    }

    pub fn len(&self) -> usize {
        self.edges.len()
    }

    pub fn is_empty(&self) -> bool {
        self.edges.is_empty()
    }

    /// Half-edges on edge `e`.
    pub fn half_edges(&self, e: usize) -> &[u32] {
        &self.uses[self.starts[e] as usize..self.starts[e + 1] as usize]
    }

    pub fn valence(&self, e: usize) -> usize {
        (self.starts[e + 1] - self.starts[e]) as usize
    }

    pub fn boundary_edge_count(&self) -> usize {
        (0..self.len()).filter(|&e| self.valence(e) == 1).count()
    }

    pub fn non_manifold_edges(&self) -> Vec<usize> {
        (0..self.len()).filter(|&e| self.valence(e) > 2).collect()
    }

    pub fn non_manifold_edge_count(&self) -> usize {
        (0..self.len()).filter(|&e| self.valence(e) > 2).count()
    }

    /// Whether the two faces on every manifold edge traverse it in opposite
    /// directions.
    pub fn is_consistently_oriented_with(&self, triangles: &[[u32; 3]]) -> bool {
        (0..self.len()).all(|e| {
            let h = self.half_edges(e);
            h.len() != 2 || direction(triangles, h[0]) != direction(triangles, h[1])
        })
    }
}

/// +1 when half-edge `h` runs from the lower to the higher vertex id.
pub fn direction(triangles: &[[u32; 3]], h: u32) -> bool {
    let f = (h / 3) as usize;
    let k = (h % 3) as usize;
    let t = triangles[f];
    t[k] < t[(k + 1) % 3]
}

/// Boundary loops as vertex sequences, each following the orientation of its
/// faces (vertex i → i+1 is a directed edge of a face). Loops are returned
/// longest first; ties by smallest vertex id, so the order is deterministic.
pub fn boundary_loops(triangles: &[[u32; 3]]) -> Vec<Vec<u32>> {
    let em = EdgeMap::build(triangles);
    boundary_loops_with(&em, triangles)
}

pub fn boundary_loops_with(em: &EdgeMap, triangles: &[[u32; 3]]) -> Vec<Vec<u32>> {
    // directed boundary edges a -> b, sorted by a
    let mut out: Vec<(u32, u32)> = Vec::new();
    for e in 0..em.len() {
        if em.valence(e) == 1 {
            let h = em.half_edges(e)[0];
            let t = triangles[(h / 3) as usize];
            let k = (h % 3) as usize;
            out.push((t[k], t[(k + 1) % 3]));
        }
    }
    out.sort_unstable();
    let mut used = vec![false; out.len()];
    let find = |a: u32, used: &[bool]| -> Option<usize> {
        let start = out.partition_point(|&(x, _)| x < a);
        (start..out.len())
            .take_while(|&i| out[i].0 == a)
            .find(|&i| !used[i])
    };
    let mut loops = Vec::new();
    for i in 0..out.len() {
        if used[i] {
            continue;
        }
        used[i] = true;
        let start = out[i].0;
        let mut lp = vec![start];
        let mut cur = out[i].1;
        let mut guard = 0;
        while cur != start && guard <= out.len() {
            lp.push(cur);
            match find(cur, &used) {
                Some(j) => {
                    used[j] = true;
                    cur = out[j].1;
                }
                None => break, // open chain at a non-manifold vertex
            }
            guard += 1;
        }
        loops.push(lp);
    }
    loops.sort_by(|a, b| {
        b.len()
            .cmp(&a.len())
            .then(a.iter().min().cmp(&b.iter().min()))
    });
    loops
}

/// Edge-connected components of the faces (faces sharing any edge, manifold
/// or not, are connected). Returns the component id of each face, numbered
/// from 0 in order of first face.
pub fn face_components(em: &EdgeMap, n_faces: usize) -> (Vec<u32>, usize) {
    let mut comp = vec![u32::MAX; n_faces];
    let mut n = 0u32;
    let mut stack = Vec::new();
    for f0 in 0..n_faces {
        if comp[f0] != u32::MAX {
            continue;
        }
        comp[f0] = n;
        stack.push(f0);
        while let Some(f) = stack.pop() {
            for k in 0..3 {
                let e = em.edge_of[3 * f + k] as usize;
                for &h in em.half_edges(e) {
                    let g = (h / 3) as usize;
                    if comp[g] == u32::MAX {
                        comp[g] = n;
                        stack.push(g);
                    }
                }
            }
        }
        n += 1;
    }
    (comp, n as usize)
}

/// Mark every face reachable from the marked ones: from face `f` across its
/// edge `e` to face `g` when `step(e, g)` allows (each face is tested once
/// it is reached). `marked` holds the seeds and, after, the flood.
pub fn flood_faces(em: &EdgeMap, marked: &mut [bool], mut step: impl FnMut(usize, usize) -> bool) {
    let mut stack: Vec<usize> = (0..marked.len()).filter(|&f| marked[f]).collect();
    while let Some(f) = stack.pop() {
        for k in 0..3 {
            let e = em.edge_of[3 * f + k] as usize;
            for &h in em.half_edges(e) {
                let g = (h / 3) as usize;
                if !marked[g] && step(e, g) {
                    marked[g] = true;
                    stack.push(g);
                }
            }
        }
    }
}

/// Vertex → the elements (triangles, tetrahedra, …) using it, in CSR
/// layout: element ids of vertex v are `list[start[v]..start[v + 1]]`.
pub fn vertex_elements<const K: usize>(nv: usize, elems: &[[u32; K]]) -> (Vec<u32>, Vec<u32>) {
    let mut start = vec![0u32; nv + 1];
    for t in elems {
        for &v in t {
            start[v as usize + 1] += 1;
        }
    }
    for i in 0..nv {
        start[i + 1] += start[i];
    }
    let mut fill = start.clone();
    let mut list = vec![0u32; start[nv] as usize];
    for (f, t) in elems.iter().enumerate() {
        for &v in t {
            list[fill[v as usize] as usize] = f as u32;
            fill[v as usize] += 1;
        }
    }
    (start, list)
}

/// Vertex → neighbouring vertices (sorted, unique), CSR layout.
pub struct VertexNeighbours {
    pub starts: Vec<u32>,
    pub list: Vec<u32>,
}

impl VertexNeighbours {
    pub fn build(n_vertices: usize, triangles: &[[u32; 3]]) -> Self {
        let mut pairs: Vec<(u32, u32)> = Vec::with_capacity(triangles.len() * 6);
        for t in triangles {
            for k in 0..3 {
                let (a, b) = (t[k], t[(k + 1) % 3]);
                pairs.push((a, b));
                pairs.push((b, a));
            }
        }
        pairs.sort_unstable();
        pairs.dedup();
        let mut starts = vec![0u32; n_vertices + 1];
        for &(a, _) in &pairs {
            starts[a as usize + 1] += 1;
        }
        for i in 0..n_vertices {
            starts[i + 1] += starts[i];
        }
        let list = pairs.into_iter().map(|(_, b)| b).collect();
        VertexNeighbours { starts, list }
    }

    pub fn of(&self, v: usize) -> &[u32] {
        &self.list[self.starts[v] as usize..self.starts[v + 1] as usize]
    }

    /// The vertices within `rings` edges of `seeds`: the seeds (each once,
    /// in order), then ring by ring, each in the order it is reached.
    pub fn rings(&self, seeds: &[u32], rings: usize) -> Vec<u32> {
        // a set the size of the answer, not of the mesh: this is called
        // once per vertex on large surfaces
        let n = self.starts.len().saturating_sub(1);
        let mut inside: rustc_hash::FxHashSet<u32> = Default::default();
        let mut out: Vec<u32> = Vec::with_capacity(seeds.len());
        for &v in seeds {
            if (v as usize) < n && inside.insert(v) {
                out.push(v);
            }
        }
        let mut start = 0;
        for _ in 0..rings {
            let end = out.len();
            for i in start..end {
                for &u in self.of(out[i] as usize) {
                    if inside.insert(u) {
                        out.push(u);
                    }
                }
            }
            start = end;
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rings_grow_one_edge_at_a_time() {
        // a strip of quads: 0-1-2-3-4 over 5-6-7-8-9
        let mut t = Vec::new();
        for i in 0..4u32 {
            t.push([i, i + 1, i + 6]);
            t.push([i, i + 6, i + 5]);
        }
        let nb = VertexNeighbours::build(10, &t);
        assert_eq!(nb.rings(&[0, 0], 0), vec![0]);
        let mut r1 = nb.rings(&[0], 1);
        r1.sort_unstable();
        assert_eq!(r1, vec![0, 1, 5, 6]);
        let r2 = nb.rings(&[0], 2);
        assert_eq!(&r2[..1], &[0]);
        let mut r2s = r2.clone();
        r2s.sort_unstable();
        assert_eq!(r2s, vec![0, 1, 2, 5, 6, 7]);
        assert_eq!(nb.rings(&[0], 9).len(), 10);
    }

    #[test]
    fn cube_is_closed_and_consistent() {
        let c = crate::samples::test_cube();
        let em = EdgeMap::build(&c.triangles);
        assert_eq!(em.len(), 18);
        assert_eq!(em.boundary_edge_count(), 0);
        assert_eq!(em.non_manifold_edge_count(), 0);
        assert!(em.is_consistently_oriented_with(&c.triangles));
        let mut t = c.triangles.clone();
        t[0].swap(1, 2);
        assert!(!em.is_consistently_oriented_with(&t));
    }

    #[test]
    fn loops_of_a_cube_with_a_missing_face_pair() {
        let mut c = crate::samples::test_cube();
        c.triangles.drain(0..2); // the z=0 face
        let loops = boundary_loops(&c.triangles);
        assert_eq!(loops.len(), 1);
        assert_eq!(loops[0].len(), 4);
    }
}
