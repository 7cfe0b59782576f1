//! Untangling a surface where it crumples: crossing triangles a few edges
//! apart are a local fold, smoothed out or cut out and spanned again.

use crate::mesh::Surface;
use crate::ops::holes;
use crate::topology::{boundary_loops, EdgeMap, VertexNeighbours};
use nalgebra::{Point3, Vector3};

/// Smooth out local folds: a pair of crossing triangles within
/// FOLD_HOPS edges of each other is a crumple of the surface, not two
/// parts passing through each other; the vertices around it are moved to
/// their neighbours' average until it is gone (a few rounds at most; the
/// boundary stays). Returns the crossings left, the number of crossings
/// untangled and the number of fin edges (faces almost back to back) left.
pub fn untangle(s: &mut Surface) -> (Vec<(usize, usize)>, usize, Vec<[u32; 2]>) {
    let nb = VertexNeighbours::build(s.vertices.len(), &s.triangles);
    let mut fixed = vec![false; s.vertices.len()];
    for lp in boundary_loops(&s.triangles) {
        for v in lp {
            fixed[v as usize] = true;
        }
    }
    let first = crate::intersect::self_intersections(s, 1000);
    let mut crossings = first.clone();
    for round in 0..UNTANGLE_ROUNDS {
        let local: Vec<(usize, usize)> = crossings
            .iter()
            .copied()
            .filter(|&(f, g)| hops_within(&nb, &s.triangles[f], &s.triangles[g], FOLD_HOPS))
            .collect();
        if local.is_empty() {
            break;
        }
        // the region: two rings around each pair, growing each round
        let seeds: Vec<u32> = local
            .iter()
            .flat_map(|&(f, g)| s.triangles[f].into_iter().chain(s.triangles[g]))
            .collect();
        let region = nb.rings(&seeds, 2 + round);
        // Taubin steps (λ, μ) over the region only: irons the fold out
        // without shrinking the tube there
        for _ in 0..20 {
            for step in [0.6, -0.63] {
                let moved: Vec<(u32, Point3<f64>)> = region
                    .iter()
                    .filter(|&&v| !fixed[v as usize] && !nb.of(v as usize).is_empty())
                    .map(|&v| {
                        let ns = nb.of(v as usize);
                        let mean = ns
                            .iter()
                            .fold(Vector3::zeros(), |a, &u| a + s.vertices[u as usize].coords)
                            / ns.len() as f64;
                        let p = s.vertices[v as usize];
                        (v, p + (mean - p.coords) * step)
                    })
                    .collect();
                for (v, p) in moved {
                    s.vertices[v as usize] = p;
                }
            }
        }
        crossings = crate::intersect::self_intersections(s, 1000);
    }
    if crossings
        .iter()
        .any(|&(f, g)| hops_within(&nb, &s.triangles[f], &s.triangles[g], FOLD_HOPS))
    {
        crossings = excise_crumples(s, crossings);
    }
    let untangled = first.len().saturating_sub(crossings.len());
    let fins = fin_edges(s);
    (crossings, untangled, fins)
}

/// Crumples that smoothing cannot iron out (a few tiny faces folded onto
/// each other): cut out a small disc of the surface round each local
/// crossing and span the hole with a faired membrane, keeping the change
/// only if the crossing is gone and none is added. The disc grows from two
/// to six rings until that works; it must be a topological disc away from
/// the surface's boundary, so the topology never changes. Returns the
/// crossings left.
fn excise_crumples(s: &mut Surface, mut crossings: Vec<(usize, usize)>) -> Vec<(usize, usize)> {
    let mut attempts = 0;
    while attempts < 64 {
        let nb = VertexNeighbours::build(s.vertices.len(), &s.triangles);
        let Some(&(f, g)) = crossings
            .iter()
            .find(|&&(f, g)| hops_within(&nb, &s.triangles[f], &s.triangles[g], FOLD_HOPS))
        else {
            break;
        };
        attempts += 1;
        let boundary: Vec<bool> = {
            let mut b = vec![false; s.vertices.len()];
            for lp in boundary_loops(&s.triangles) {
                for v in lp {
                    b[v as usize] = true;
                }
            }
            b
        };
        let mut done = false;
        for rings in 2..=6 {
            let mut inside = vec![false; s.vertices.len()];
            let seeds: Vec<u32> = s.triangles[f].into_iter().chain(s.triangles[g]).collect();
            for v in nb.rings(&seeds, rings) {
                inside[v as usize] = true;
            }
            // faces with a corner inside; their outer corners stay
            let remove: Vec<bool> = s
                .triangles
                .iter()
                .map(|t| t.iter().any(|&v| inside[v as usize]))
                .collect();
            let touches_boundary = s
                .triangles
                .iter()
                .zip(&remove)
                .any(|(t, &r)| r && t.iter().any(|&v| boundary[v as usize]));
            if touches_boundary {
                break;
            }
            // a disc (Euler characteristic 1), or a disc with tiny handles
            // (−1, −3, …: the crumple is where the segmentation glued the
            // surface to itself), which the membrane removes
            let removed: Vec<[u32; 3]> = s
                .triangles
                .iter()
                .zip(&remove)
                .filter(|(_, &r)| r)
                .map(|(t, _)| *t)
                .collect();
            let mut verts: Vec<u32> = removed.iter().flatten().copied().collect();
            verts.sort_unstable();
            verts.dedup();
            let edges = EdgeMap::build(&removed).len();
            if verts.len() as i64 - edges as i64 + removed.len() as i64 > 1 {
                continue;
            }
            let mut trial = s.clone();
            let group = trial.face_group[f];
            let keep: Vec<bool> = remove.iter().map(|r| !r).collect();
            trial.retain_faces(&keep);
            let loops = boundary_loops(&trial.triangles);
            let before = boundary_loops(&s.triangles).len();
            if loops.len() != before + 1 {
                continue; // not a disc (an annulus, or pinched)
            }
            let Some(hole) = loops
                .into_iter()
                .find(|l| l.iter().all(|&v| !boundary[v as usize]))
            else {
                continue;
            };
            holes::fill_membrane(&mut trial, &hole, group, true);
            trial.remove_unused_vertices();
            let left = crate::intersect::self_intersections(&trial, 1000);
            if left.len() < crossings.len() {
                *s = trial;
                crossings = left;
                done = true;
                break;
            }
        }
        if !done {
            break;
        }
    }
    crossings
}

/// Edges where the surface turns back on itself by more than FIN_DEG
/// (the two faces almost back to back): a fin or a crumple that no wall
/// can be offset from. The rims of flat caps turn by 90–115°.
fn fin_edges(s: &Surface) -> Vec<[u32; 2]> {
    let em = EdgeMap::build(&s.triangles);
    let cos_fin = FIN_DEG.to_radians().cos();
    (0..em.len())
        .filter(|&e| {
            let h = em.half_edges(e);
            h.len() == 2 && {
                let a = s.face_normal_scaled((h[0] / 3) as usize);
                let b = s.face_normal_scaled((h[1] / 3) as usize);
                a.norm() > 0.0 && b.norm() > 0.0 && a.normalize().dot(&b.normalize()) < cos_fin
            }
        })
        .map(|e| em.edges[e])
        .collect()
}

/// Turning angle between neighbouring faces above which an edge is a fin.
const FIN_DEG: f64 = 125.0;

/// Whether some vertex of `b` is within `max` edges of a vertex of `a`.
fn hops_within(nb: &VertexNeighbours, a: &[u32; 3], b: &[u32; 3], max: usize) -> bool {
    let mut seen: Vec<u32> = a.to_vec();
    let mut frontier = seen.clone();
    for _ in 0..=max {
        if frontier.iter().any(|v| b.contains(v)) {
            return true;
        }
        let mut next = Vec::new();
        for &v in &frontier {
            for &u in nb.of(v as usize) {
                if !seen.contains(&u) {
                    seen.push(u);
                    next.push(u);
                }
            }
        }
        frontier = next;
    }
    false
}

/// Crossing triangles at most this many edges apart are a local fold.
const FOLD_HOPS: usize = 4;
/// Smoothing rounds against local folds.
const UNTANGLE_ROUNDS: usize = 4;

/// Group of the face on the first edge of a boundary loop.
/// The group of the face along a boundary loop's first edge (0 if none).
pub fn group_next_to(s: &Surface, em: &EdgeMap, lp: &[u32]) -> u32 {
    let (a, b) = (lp[0], lp[1 % lp.len()]);
    let key = if a < b { [a, b] } else { [b, a] };
    em.edges
        .binary_search(&key)
        .ok()
        .and_then(|e| em.half_edges(e).first().copied())
        .map(|h| s.face_group[(h / 3) as usize])
        .unwrap_or(0)
}

/// Where two parts of the tube passed through each other (a segmentation
/// that fused touching loops) and how they were pulled apart.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct Separated {
    /// Crossing pairs of triangles far apart on the surface, before.
    pub crossings: usize,
    /// Vertices moved.
    pub moved_vertices: usize,
    /// The largest distance a vertex moved, cm.
    pub max_moved_cm: f64,
    /// Where the first crossing was, cm.
    pub at: [f64; 3],
}

/// Pull apart two parts of the tube that pass through each other over
/// small patches. Each side of every crossing pair far apart on the surface
/// (more than FOLD_HOPS edges: not a local crumple) is moved back along
/// its own inward normal, into its own lumen, a quarter of the mean edge
/// per round, with its ring at half that, until no such crossing is left:
/// the two loops then touch instead of crossing, and thicken thins the
/// walls where they meet. Nothing is changed (None) where that would move
/// a vertex farther than `max_move`, cm, or leaves a crossing after
/// SEPARATE_ROUNDS rounds: then the patches are not small, and the surface
/// stays as it was for the caller to refuse. Boundary vertices stay.
pub fn separate_fused(
    s: &mut Surface,
    crossings: &[(usize, usize)],
    max_move: f64,
) -> Option<Separated> {
    let nb = VertexNeighbours::build(s.vertices.len(), &s.triangles);
    let far = |c: &[(usize, usize)], s: &Surface| -> Vec<(usize, usize)> {
        c.iter()
            .copied()
            .filter(|&(f, g)| !hops_within(&nb, &s.triangles[f], &s.triangles[g], FOLD_HOPS))
            .collect()
    };
    let first = far(crossings, s);
    if first.is_empty() || first.len() < crossings.len() {
        // none to separate, or local folds left as well: not this case
        return None;
    }
    let mut fixed = vec![false; s.vertices.len()];
    for lp in boundary_loops(&s.triangles) {
        for v in lp {
            fixed[v as usize] = true;
        }
    }
    let original = s.vertices.clone();
    let step = 0.25 * s.mean_edge_length();
    let at = s.triangle_points(first[0].0)[0];
    let mut pairs = first.clone();
    for _ in 0..SEPARATE_ROUNDS {
        let normals = s.vertex_normals();
        let mut weight = vec![0.0f64; s.vertices.len()];
        for &(f, g) in &pairs {
            for &v in s.triangles[f].iter().chain(&s.triangles[g]) {
                weight[v as usize] = 1.0;
                for &u in nb.of(v as usize) {
                    let w = &mut weight[u as usize];
                    *w = w.max(0.5);
                }
            }
        }
        for (v, &w) in weight.iter().enumerate() {
            if w > 0.0 && !fixed[v] {
                s.vertices[v] -= normals[v] * (w * step);
            }
        }
        let moved = s
            .vertices
            .iter()
            .zip(&original)
            .map(|(a, b)| (a - b).norm())
            .fold(0.0, f64::max);
        if moved > max_move {
            s.vertices = original;
            return None;
        }
        let all = crate::intersect::self_intersections(s, 4096);
        pairs = far(&all, s);
        if all.is_empty() {
            let dist: Vec<f64> = s
                .vertices
                .iter()
                .zip(&original)
                .map(|(a, b)| (a - b).norm())
                .collect();
            return Some(Separated {
                crossings: first.len(),
                moved_vertices: dist.iter().filter(|&&d| d > 0.0).count(),
                max_moved_cm: dist.iter().copied().fold(0.0, f64::max),
                at: [at.x, at.y, at.z],
            });
        }
        if pairs.len() < all.len() {
            // the moves folded the surface locally: give up
            break;
        }
    }
    s.vertices = original;
    None
}

/// Most rounds of [`separate_fused`].
const SEPARATE_ROUNDS: usize = 40;
