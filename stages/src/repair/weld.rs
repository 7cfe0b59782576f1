//! Weld vertices closer than a tolerance (a k-d tree query per vertex and a
//! union–find; each cluster keeps its lowest-numbered vertex's position, so
//! the result does not depend on thread timing or hash order).

use kiddo::{ImmutableKdTree, SquaredEuclidean};
use nalgebra::Point3;

/// Returns, for each vertex, the vertex it is merged into (itself if kept)
/// and the number of vertices merged away.
pub fn weld_map(vertices: &[Point3<f64>], tolerance: f64) -> (Vec<u32>, usize) {
    let n = vertices.len();
    let mut parent: Vec<u32> = (0..n as u32).collect();
    if tolerance <= 0.0 || n < 2 {
        return (parent, 0);
    }
    let pts: Vec<[f64; 3]> = vertices.iter().map(|p| [p.x, p.y, p.z]).collect();
    let tree: ImmutableKdTree<f64, 3> = ImmutableKdTree::new_from_slice(&pts);
    let r2 = tolerance * tolerance;
    fn find(parent: &mut [u32], mut x: u32) -> u32 {
        while parent[x as usize] != x {
            let p = parent[x as usize];
            parent[x as usize] = parent[p as usize];
            x = p;
        }
        x
    }
    for (i, p) in pts.iter().enumerate() {
        for nb in tree.within_unsorted::<SquaredEuclidean>(p, r2) {
            let j = nb.item as u32;
            if j as usize == i {
                continue;
            }
            let (a, b) = (find(&mut parent, i as u32), find(&mut parent, j));
            if a != b {
                // lowest index is the representative
                let (lo, hi) = if a < b { (a, b) } else { (b, a) };
                parent[hi as usize] = lo;
            }
        }
    }
    let mut merged = 0;
    for i in 0..n {
        let r = find(&mut parent, i as u32);
        parent[i] = r;
        if r as usize != i {
            merged += 1;
        }
    }
    (parent, merged)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn close_points_merge_into_lowest_index() {
        let v = vec![
            Point3::new(0.0, 0.0, 0.0),
            Point3::new(1.0, 0.0, 0.0),
            Point3::new(1e-9, 0.0, 0.0),
            Point3::new(1.0, 1e-9, 0.0),
            Point3::new(5.0, 0.0, 0.0),
        ];
        let (m, n) = weld_map(&v, 1e-6);
        assert_eq!(m, vec![0, 1, 0, 1, 4]);
        assert_eq!(n, 2);
    }

    #[test]
    fn many_coincident_points_do_not_break_the_tree() {
        let v: Vec<_> = (0..500)
            .map(|i| Point3::new((i % 2) as f64, 0.0, 0.0))
            .collect();
        let (m, n) = weld_map(&v, 1e-6);
        assert_eq!(n, 498);
        assert!(m.iter().all(|&r| r < 2));
    }
}
