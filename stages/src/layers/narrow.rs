//! Columns no wider than the wall is thick.
//!
//! A prism much wider than the wall is thick gives flat tetrahedra, and a
//! wall of flat linear tetrahedra holds its volume only on average over
//! each node's patch: under load, the cells' J spreads in proportion to
//! their width over the wall's thickness (the Sigmoid of the corpus at
//! 1 kPa: ±0.17 at 5.4 times, ±0.12 at 3.2 and ±0.09 at 2.1). More
//! layers do not mend it, because the width is the trouble: the tube's
//! triangles are bisected here wherever an edge is longer than
//! `max_aspect` times the wall's thickness under it.
//!
//! Each pass bisects the marked edges by Rivara's longest-edge rule: the
//! longest edge of a triangle with an edge too wide for the wall is
//! marked, and then the longest edge of each triangle with a marked edge,
//! until no triangle has a marked edge but not its longest. Each triangle is then cut from the
//! middle of its longest edge to the opposite corner, and each half once
//! more where its other old edge is marked: two, three or four triangles,
//! conforming with their neighbours, their angles at least half the old
//! ones. An edge's middle on the lumen has its serosa partner in the
//! middle of the partner edge, so the wall keeps its layout (vertex `i`
//! on the lumen, `i + n` its partner), its shape (the new vertices lie on
//! the old faces), its volume and its planar ends.

use super::Prisms;
use crate::mesh::Surface;
use nalgebra::Point3;
use rustc_hash::FxHashMap;

/// What narrowing the columns did.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Narrowed {
    /// The bound on a column's width over the wall's thickness.
    pub max_aspect: f64,
    /// The widest column's width over its thickness, before and after.
    pub aspect_before: f64,
    pub aspect_after: f64,
    /// Tube triangles (prisms per layer), before and after.
    pub prisms_before: usize,
    pub prisms_after: usize,
    /// Passes of bisection.
    pub passes: usize,
    /// True when the prism budget stopped the bisection before every
    /// column met the bound.
    pub capped: bool,
}

/// At most this many passes: a column's width halves in about two, so a
/// column 2⁸ times too wide is the most one case can narrow.
const MAX_PASSES: usize = 16;

fn key(a: u32, b: u32) -> (u32, u32) {
    (a.min(b), a.max(b))
}

/// The tube's state while it is bisected: lumen and serosa positions by
/// lumen index, tube triangles with their groups, end-ring edges.
struct Tube {
    lumen: Vec<Point3<f64>>,
    serosa: Vec<Point3<f64>>,
    tube: Vec<([u32; 3], u32, u32)>,
    ends: Vec<([u32; 2], u32)>,
}

impl Tube {
    /// An edge's width (the longer of its lumen and serosa lengths) and
    /// the wall's thickness under it (the mean of its two columns').
    fn width_and_thickness(&self, a: u32, b: u32) -> (f64, f64) {
        let (a, b) = (a as usize, b as usize);
        let w = (self.lumen[a] - self.lumen[b])
            .norm()
            .max((self.serosa[a] - self.serosa[b]).norm());
        let t = 0.5
            * ((self.serosa[a] - self.lumen[a]).norm() + (self.serosa[b] - self.lumen[b]).norm());
        (w, t)
    }

    fn aspect(&self, a: u32, b: u32) -> f64 {
        let (w, t) = self.width_and_thickness(a, b);
        if t > 0.0 {
            w / t
        } else {
            f64::INFINITY
        }
    }

    fn widest(&self) -> f64 {
        self.tube
            .iter()
            .flat_map(|(t, _, _)| (0..3).map(move |k| (t[k], t[(k + 1) % 3])))
            .map(|(a, b)| self.aspect(a, b))
            .fold(0.0, f64::max)
    }

    /// The longest edge of a triangle, as the position k of its first
    /// corner (edge t[k] → t[k+1]); ties go to the smaller vertex pair so
    /// that both triangles of an edge agree.
    fn longest(&self, t: &[u32; 3]) -> usize {
        let len = |k: usize| {
            let (a, b) = (t[k] as usize, t[(k + 1) % 3] as usize);
            (self.lumen[a] - self.lumen[b]).norm()
        };
        (0..3)
            .max_by(|&i, &j| {
                len(i)
                    .total_cmp(&len(j))
                    .then_with(|| key(t[j], t[(j + 1) % 3]).cmp(&key(t[i], t[(i + 1) % 3])))
            })
            .unwrap_or(0)
    }

    /// The edges to bisect this pass: the too wide ones and Rivara's
    /// closure of them.
    fn marked(&self, max_aspect: f64) -> FxHashMap<(u32, u32), u32> {
        let longest: Vec<(u32, u32)> = self
            .tube
            .iter()
            .map(|(t, _, _)| {
                let k = self.longest(t);
                key(t[k], t[(k + 1) % 3])
            })
            .collect();
        // a triangle too wide is halved across its longest edge (its other
        // edges are the longest of its halves, next pass): each pass about
        // doubles the prisms where they are too wide, not quadruples them
        let mut marked: FxHashMap<(u32, u32), u32> = FxHashMap::default();
        for ((t, _, _), l) in self.tube.iter().zip(&longest) {
            if (0..3).any(|k| self.aspect(t[k], t[(k + 1) % 3]) > max_aspect) {
                marked.insert(*l, u32::MAX);
            }
        }
        if marked.is_empty() {
            return marked;
        }
        loop {
            let mut grew = false;
            for ((t, _, _), l) in self.tube.iter().zip(&longest) {
                let any = (0..3).any(|k| marked.contains_key(&key(t[k], t[(k + 1) % 3])));
                if any && !marked.contains_key(l) {
                    marked.insert(*l, u32::MAX);
                    grew = true;
                }
            }
            if !grew {
                return marked;
            }
        }
    }

    /// One pass: a middle vertex for each marked edge, each triangle cut
    /// into two to four, each end-ring edge into two.
    fn bisect(&mut self, marked: &mut FxHashMap<(u32, u32), u32>) {
        let mut edges: Vec<(u32, u32)> = marked.keys().copied().collect();
        edges.sort_unstable();
        for e in edges {
            let (a, b) = (e.0 as usize, e.1 as usize);
            let m = self.lumen.len() as u32;
            self.lumen.push(Point3::from(
                (self.lumen[a].coords + self.lumen[b].coords) * 0.5,
            ));
            self.serosa.push(Point3::from(
                (self.serosa[a].coords + self.serosa[b].coords) * 0.5,
            ));
            marked.insert(e, m);
        }
        let mid = |a: u32, b: u32| marked.get(&key(a, b)).copied();
        let mut tube = Vec::with_capacity(2 * self.tube.len());
        for &(t, gl, gs) in &self.tube {
            if !(0..3).any(|k| mid(t[k], t[(k + 1) % 3]).is_some()) {
                tube.push((t, gl, gs));
                continue;
            }
            // rotate so that the longest edge (marked by the closure) is t0 → t1
            let k = self.longest(&t);
            let [t0, t1, t2] = [t[k], t[(k + 1) % 3], t[(k + 2) % 3]];
            let Some(m0) = mid(t0, t1) else {
                tube.push((t, gl, gs));
                continue;
            };
            match mid(t2, t0) {
                Some(m20) => {
                    tube.push(([t0, m0, m20], gl, gs));
                    tube.push(([m0, t2, m20], gl, gs));
                }
                None => tube.push(([t0, m0, t2], gl, gs)),
            }
            match mid(t1, t2) {
                Some(m12) => {
                    tube.push(([m0, t1, m12], gl, gs));
                    tube.push(([m0, m12, t2], gl, gs));
                }
                None => tube.push(([m0, t1, t2], gl, gs)),
            }
        }
        self.tube = tube;
        let mut ends = Vec::with_capacity(self.ends.len());
        for &([x, y], g) in &self.ends {
            match mid(x, y) {
                Some(m) => {
                    ends.push(([x, m], g));
                    ends.push(([m, y], g));
                }
                None => ends.push(([x, y], g)),
            }
        }
        self.ends = ends;
    }

    /// The wall in thicken's layout: lumen `0..n`, partners `n..2n`; the
    /// lumen face `[a c b]` and the serosa face `[a+n b+n c+n]` of each
    /// tube triangle `[a b c]`; then each end-ring edge's quad.
    fn wall(&self, groups: &[String]) -> Surface {
        let n = self.lumen.len() as u32;
        let mut vertices = self.lumen.clone();
        vertices.extend_from_slice(&self.serosa);
        let mut triangles = Vec::with_capacity(2 * self.tube.len() + 2 * self.ends.len());
        let mut face_group = Vec::with_capacity(triangles.capacity());
        for &([a, b, c], gl, gs) in &self.tube {
            triangles.push([a, c, b]);
            face_group.push(gl);
            triangles.push([a + n, b + n, c + n]);
            face_group.push(gs);
        }
        for &([x, y], g) in &self.ends {
            // the quad's outward cycle x → y → y' → x'
            triangles.push([x, y, y + n]);
            triangles.push([x, y + n, x + n]);
            face_group.extend([g, g]);
        }
        Surface {
            vertices,
            triangles,
            face_group,
            groups: groups.to_vec(),
        }
    }
}

impl Prisms<'_> {
    /// The wall with its tube triangles bisected until no column is wider
    /// than `max_aspect` times the wall's thickness under it, or the
    /// prisms would pass `max_prisms` (then `capped`). None when every
    /// column already meets the bound (or `max_aspect` is not positive).
    pub fn narrowed(&self, max_aspect: f64, max_prisms: usize) -> (Option<Surface>, Narrowed) {
        let n = self.n;
        let p = &self.wall.vertices;
        let mut tube = Tube {
            lumen: p[..n].to_vec(),
            serosa: p[n..2 * n].to_vec(),
            tube: self.tube.clone(),
            ends: self.ends.clone(),
        };
        let aspect_before = tube.widest();
        let mut report = Narrowed {
            max_aspect,
            aspect_before,
            aspect_after: aspect_before,
            prisms_before: tube.tube.len(),
            prisms_after: tube.tube.len(),
            passes: 0,
            capped: false,
        };
        if !(max_aspect > 0.0) || !(aspect_before > max_aspect) {
            return (None, report);
        }
        while report.passes < MAX_PASSES {
            let mut marked = tube.marked(max_aspect);
            if marked.is_empty() {
                break;
            }
            // a triangle gains one triangle per marked edge
            let gain: usize = tube
                .tube
                .iter()
                .map(|(t, _, _)| {
                    (0..3)
                        .filter(|&k| marked.contains_key(&key(t[k], t[(k + 1) % 3])))
                        .count()
                })
                .sum();
            if tube.tube.len() + gain > max_prisms {
                report.capped = true;
                break;
            }
            tube.bisect(&mut marked);
            report.passes += 1;
        }
        report.aspect_after = tube.widest();
        report.prisms_after = tube.tube.len();
        if report.passes == 0 {
            return (None, report);
        }
        (Some(tube.wall(&self.wall.groups)), report)
    }
}
