//! A wall of prisms, layered through its thickness and split into
//! tetrahedra conformingly.
//!
//! The offset wall (thicken's `build`) gives every lumen vertex `i` its
//! serosa partner `i + n`: over each tube triangle the wall is a prism.
//! Its `layers` layers are the prisms between the lumen, `layers − 1`
//! surfaces interpolated between each vertex and its partner, and the
//! serosa. Each prism is split into three tetrahedra by the rule of the
//! global vertex order: with the triangle's vertices sorted, `v0 < v1 <
//! v2`, the tetrahedra are `[B0 B1 B2 T0]`, `[B1 B2 T0 T1]`, `[B2 T0 T1
//! T2]` (B bottom, T top), so that the side quad over an edge `i < j` is
//! always cut from the bottom of `j` to the top of `i`. Two prisms that
//! share an edge cut their common quad the same way: the mesh is
//! conforming without any search.
//!
//! The ends stay planar (the layers' ring vertices lie on the segment
//! between two points of the end plane), every lumen and serosa triangle
//! is kept as a boundary face with its group, and the side quads over the
//! end rings are the inlet and outlet.

use crate::mesh::Surface;
use nalgebra::Point3;
use rustc_hash::FxHashMap;

mod narrow;
pub use narrow::Narrowed;

/// Why a wall is not a wall of prisms (it is then meshed another way).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LayersError {
    /// The wall has no lumen-to-serosa partner for every vertex (the
    /// distance method's walls, or a wall of another origin).
    #[error("the wall has no serosa partner for every lumen vertex ({0})")]
    NoPartners(String),
    /// Some prisms are twisted or flattened so much that their tetrahedra
    /// invert.
    #[error(
        "{count} of the layered wall's {total} tetrahedra would be inverted or flat (the first near ({:.2}, {:.2}, {:.2}) cm)",
        at[0], at[1], at[2]
    )]
    Inverted {
        count: usize,
        total: usize,
        at: [f64; 3],
    },
}

/// The prisms of an offset wall: `n` lumen vertices (`0..n`) and their
/// serosa partners (`n..2n`).
#[derive(Debug, Clone)]
pub struct Prisms<'a> {
    wall: &'a Surface,
    n: usize,
    /// Tube triangles (normal from the lumen towards the serosa), their
    /// lumen face's and serosa face's group.
    tube: Vec<([u32; 3], u32, u32)>,
    /// End-ring edges `x → y` (lumen indices) in the outward cycle of
    /// their end face, and the end's group.
    ends: Vec<([u32; 2], u32)>,
}

fn group_name(w: &Surface, f: usize) -> &str {
    w.groups
        .get(w.face_group[f] as usize)
        .map(|s| s.as_str())
        .unwrap_or("")
}

fn side_is(name: &str, side: &str) -> bool {
    name == side || name.strip_prefix(side).is_some_and(|r| r.starts_with('/'))
}

/// Recognise the layout thicken's offset writes: vertices `0..n` on the
/// lumen and `n..2n` their partners; faces `2f` (lumen, `[a c b]`) and
/// `2f + 1` (serosa, `[a+n b+n c+n]`) for each tube triangle `[a b c]`;
/// then the end annuli, quads between a ring edge and its partner.
pub fn prisms(wall: &Surface) -> Result<Prisms<'_>, LayersError> {
    let nv = wall.vertices.len();
    let no = |why: &str| Err(LayersError::NoPartners(why.to_string()));
    if nv == 0 || nv % 2 != 0 {
        return no("an odd number of vertices");
    }
    let n = nv / 2;
    let nf = wall.triangles.len();
    let mut tube = Vec::new();
    let mut f = 0;
    while f + 1 < nf && side_is(group_name(wall, f), "lumen") {
        let l = wall.triangles[f];
        let s = wall.triangles[f + 1];
        if !side_is(group_name(wall, f + 1), "serosa") {
            return no("a lumen face without its serosa face");
        }
        let [a, c, b] = l;
        let m = n as u32;
        if a >= m || b >= m || c >= m || s != [a + m, b + m, c + m] {
            return no("a serosa face that is not its lumen face's partner");
        }
        tube.push(([a, b, c], wall.face_group[f], wall.face_group[f + 1]));
        f += 2;
    }
    if tube.is_empty() {
        return no("no lumen faces first");
    }
    let mut ends = Vec::new();
    let mut seen: FxHashMap<[u32; 2], usize> = FxHashMap::default();
    for (k, t) in wall.triangles.iter().enumerate().skip(f) {
        let name = group_name(wall, k);
        if name != "inlet" && name != "outlet" {
            return no("a face after the lumen and serosa that is not on an end");
        }
        for i in 0..3 {
            let (x, y) = (t[i], t[(i + 1) % 3]);
            if x != y && (x as usize) < n && (y as usize) < n {
                let key = if x < y { [x, y] } else { [y, x] };
                if seen.insert(key, ends.len()).is_none() {
                    ends.push(([x, y], wall.face_group[k]));
                }
            }
        }
    }
    // every lumen vertex has a partner on the serosa faces
    let mut on_tube = vec![false; n];
    for (t, _, _) in &tube {
        for &v in t {
            on_tube[v as usize] = true;
        }
    }
    if on_tube.iter().any(|u| !u) {
        return no("a vertex on no tube triangle");
    }
    Ok(Prisms {
        wall,
        n,
        tube,
        ends,
    })
}

/// A layered wall: tetrahedra, and its boundary faces (oriented out of the
/// wall) with the wall surface's group of each.
#[derive(Debug, Clone, PartialEq)]
pub struct Layered {
    pub vertices: Vec<Point3<f64>>,
    pub tets: Vec<[u32; 4]>,
    pub faces: Vec<[u32; 3]>,
    pub face_group: Vec<u32>,
    pub layers: usize,
    /// Nodes inside the wall that untangling moved.
    pub moved: usize,
}

impl<'a> Prisms<'a> {
    /// Lumen vertices.
    pub fn n(&self) -> usize {
        self.n
    }

    /// Tube triangles.
    pub fn prisms(&self) -> usize {
        self.tube.len()
    }

    /// Median wall thickness (vertex to partner) and median lumen edge.
    pub fn median_thickness_and_edge(&self) -> (f64, f64) {
        let p = &self.wall.vertices;
        let mut t: Vec<f64> = (0..self.n).map(|i| (p[i + self.n] - p[i]).norm()).collect();
        let mut e: Vec<f64> = self
            .tube
            .iter()
            .flat_map(|(tri, _, _)| {
                (0..3).map(move |k| (p[tri[k] as usize] - p[tri[(k + 1) % 3] as usize]).norm())
            })
            .collect();
        (median(&mut t), median(&mut e))
    }

    /// The number of layers for the wall's thickness: about one per lumen
    /// edge length of thickness, at least 3 (a lumen, a middle and a
    /// serosal layer of cells) and at most 6.
    pub fn automatic_layers(&self) -> usize {
        let (t, e) = self.median_thickness_and_edge();
        if !(e > 0.0) {
            return 3;
        }
        ((t / e).ceil() as usize).clamp(3, 6)
    }

    /// The wall in `layers` layers of prisms, three tetrahedra each. Where
    /// the offset twists a prism (at creases, and beside end rings whose
    /// offsets keep to the end plane) some of its tetrahedra come out flat
    /// or inverted; the nodes inside the wall are then moved until every
    /// tetrahedron has at least a tenth of its volume in a right prism
    /// ([`untangle`]), nodes on an end only in its plane. Where that does
    /// not untangle it, the serosa's nodes give way within their tangent
    /// planes, and then the lumen's (along the ring on an end).
    pub fn layered(&self, layers: usize) -> Result<Layered, LayersError> {
        let layers = layers.max(1);
        let (mut vertices, tets, floor) = self.columns(layers);
        let (faces, face_group) = self.boundary(layers);
        let end_normal = end_normals(&vertices, &faces, &face_group, 2 * self.tube.len());
        let motion = self.inner_motion(layers, vertices.len(), &faces, &face_group, &end_normal);
        let mut moved = untangle(&mut vertices, &tets, &floor, &motion);
        // Twisted beside an end ring, a prism's outer tetrahedron can have
        // three serosa corners and one on the end: then the serosa gives
        // way too, each of its nodes within its tangent plane (along the
        // ring, on an end), as little as untangling needs.
        let inverted = |x: &[Point3<f64>]| {
            tets.iter()
                .any(|t| !(crate::msh::signed_volume(&t.map(|v| x[v as usize])) > 0.0))
        };
        if inverted(&vertices) {
            let (m, serosa) = (self.tube.len(), layers * self.n..vertices.len());
            let outer = self.tangent_motion(
                &vertices,
                &faces[m..2 * m],
                serosa,
                &faces,
                &face_group,
                &end_normal,
                motion,
            );
            moved += untangle(&mut vertices, &tets, &floor, &outer);
            // a column that leaves its lumen vertex against a face there
            // (where the offset surface crumples): the lumen gives way too
            if inverted(&vertices) {
                let inner = self.tangent_motion(
                    &vertices,
                    &faces[..m],
                    0..self.n,
                    &faces,
                    &face_group,
                    &end_normal,
                    outer,
                );
                moved += untangle(&mut vertices, &tets, &floor, &inner);
            }
        }
        if let Some((bad, at)) = self.bad_cells(layers, &vertices, &tets) {
            return Err(LayersError::Inverted {
                count: bad,
                total: tets.len(),
                at: [at.x, at.y, at.z],
            });
        }
        Ok(Layered {
            vertices,
            tets,
            faces,
            face_group,
            layers,
            moved,
        })
    }

    /// The nodes of `layers` layers (layer k at k/layers of the way from
    /// each lumen vertex to its partner), the three tetrahedra of each
    /// prism (split by global vertex order, so that neighbours agree), and
    /// each tetrahedron's floor for [`untangle`]: a tenth of its volume in
    /// the right prism over its lumen triangle.
    fn columns(&self, layers: usize) -> (Vec<Point3<f64>>, Vec<[u32; 4]>, Vec<f64>) {
        let n = self.n;
        let p = &self.wall.vertices;
        let mut vertices = Vec::with_capacity(n * (layers + 1));
        for k in 0..=layers {
            let s = k as f64 / layers as f64;
            for i in 0..n {
                vertices.push(Point3::from(p[i].coords * (1.0 - s) + p[i + n].coords * s));
            }
        }
        let id = |k: usize, v: u32| (k * n) as u32 + v;
        let mut tets = Vec::with_capacity(3 * layers * self.tube.len());
        let mut floor = Vec::with_capacity(tets.capacity());
        for (t, _, _) in &self.tube {
            let mut v = *t;
            v.sort_unstable();
            // an odd permutation of the tube triangle flips every tetrahedron
            let odd = !(v == *t || v == [t[1], t[2], t[0]] || v == [t[2], t[0], t[1]]);
            let [a, b, c] = t.map(|x| p[x as usize]);
            let area = 0.5 * (b - a).cross(&(c - a)).norm();
            let thick = t
                .iter()
                .map(|&x| (p[x as usize + n] - p[x as usize]).norm())
                .sum::<f64>()
                / 3.0;
            let ideal = area * thick / layers as f64 / 3.0;
            for k in 0..layers {
                let (b, u) = (v.map(|x| id(k, x)), v.map(|x| id(k + 1, x)));
                for mut tet in [
                    [b[0], b[1], b[2], u[0]],
                    [b[1], b[2], u[0], u[1]],
                    [b[2], u[0], u[1], u[2]],
                ] {
                    if odd {
                        tet.swap(0, 1);
                    }
                    tets.push(tet);
                    floor.push(0.1 * ideal);
                }
            }
        }
        (vertices, tets, floor)
    }

    /// The layered wall's boundary faces, oriented out of the wall, with
    /// their groups: the lumen's, the serosa's (layer `layers`), then each
    /// end's, two triangles per ring edge and layer.
    fn boundary(&self, layers: usize) -> (Vec<[u32; 3]>, Vec<u32>) {
        let n = self.n;
        let id = |k: usize, v: u32| (k * n) as u32 + v;
        let mut faces = Vec::with_capacity(2 * self.tube.len() + 2 * layers * self.ends.len());
        let mut face_group = Vec::with_capacity(faces.capacity());
        for &([a, b, c], gl, _) in &self.tube {
            faces.push([a, c, b]);
            face_group.push(gl);
        }
        for &([a, b, c], _, gs) in &self.tube {
            faces.push([id(layers, a), id(layers, b), id(layers, c)]);
            face_group.push(gs);
        }
        for &([x, y], g) in &self.ends {
            let (lo, hi) = (x.min(y), x.max(y));
            for k in 0..layers {
                // the outward cycle x_k → y_k → y_k+1 → x_k+1, cut from
                // the bottom of `hi` to the top of `lo`
                let cycle = [id(k, x), id(k, y), id(k + 1, y), id(k + 1, x)];
                for tri in [
                    [id(k, lo), id(k, hi), id(k + 1, lo)],
                    [id(k, hi), id(k + 1, hi), id(k + 1, lo)],
                ] {
                    let in_cycle: Vec<u32> =
                        cycle.iter().copied().filter(|c| tri.contains(c)).collect();
                    // (always three: a ring edge joins two vertices)
                    if let [p, q, r] = in_cycle[..] {
                        faces.push([p, q, r]);
                        face_group.push(g);
                    }
                }
            }
        }
        (faces, face_group)
    }

    /// What may move when the wall is untangled: nodes inside the wall
    /// freely, nodes inside an end in its plane (`end_normal`).
    fn inner_motion(
        &self,
        layers: usize,
        nodes: usize,
        faces: &[[u32; 3]],
        face_group: &[u32],
        end_normal: &FxHashMap<u32, nalgebra::Vector3<f64>>,
    ) -> Vec<Motion> {
        let mut motion = vec![Motion::Fixed; nodes];
        for m in motion.iter_mut().take(layers * self.n).skip(self.n) {
            *m = Motion::Free;
        }
        for (f, &g) in faces.iter().zip(face_group).skip(2 * self.tube.len()) {
            let nrm = end_normal[&g];
            for &v in f {
                if motion[v as usize] == Motion::Free && nrm.norm() > 0.0 {
                    motion[v as usize] = Motion::InPlane(nrm.normalize());
                }
            }
        }
        motion
    }

    /// `motion` with the nodes `nodes` of one side (the faces `side` of the
    /// boundary) free within their tangent planes, and those on an end
    /// ring along the ring.
    #[allow(clippy::too_many_arguments)]
    fn tangent_motion(
        &self,
        vertices: &[Point3<f64>],
        side: &[[u32; 3]],
        nodes: std::ops::Range<usize>,
        faces: &[[u32; 3]],
        face_group: &[u32],
        end_normal: &FxHashMap<u32, nalgebra::Vector3<f64>>,
        motion: Vec<Motion>,
    ) -> Vec<Motion> {
        let mut normal = vec![nalgebra::Vector3::zeros(); vertices.len()];
        for f in side {
            let [a, b, c] = f.map(|v| vertices[v as usize]);
            let nf = (b - a).cross(&(c - a));
            for &v in f {
                normal[v as usize] += nf;
            }
        }
        let mut moving = motion;
        for v in nodes.clone() {
            if normal[v].norm() > 0.0 {
                moving[v] = Motion::InPlane(normal[v].normalize());
            }
        }
        for (f, &g) in faces.iter().zip(face_group).skip(2 * self.tube.len()) {
            let e = end_normal[&g];
            for &v in f {
                if nodes.contains(&(v as usize)) {
                    let along = normal[v as usize].cross(&e);
                    moving[v as usize] = if along.norm() > 0.0 {
                        Motion::Along(along.normalize())
                    } else {
                        Motion::Fixed
                    };
                }
            }
        }
        moving
    }

    /// How many cells are bad, and where the first is: tetrahedra that are
    /// flat or inverted, and columns that no longer run from the lumen
    /// towards the serosa side (positive tetrahedra do not make a wall if
    /// the serosa has been folded through the lumen). None when all are
    /// good.
    fn bad_cells(
        &self,
        layers: usize,
        vertices: &[Point3<f64>],
        tets: &[[u32; 4]],
    ) -> Option<(usize, Point3<f64>)> {
        let n = self.n;
        let mut bad = 0;
        let mut first_bad = None;
        let mut lumen_normal = vec![nalgebra::Vector3::zeros(); n];
        for (t, _, _) in &self.tube {
            let [a, b, c] = t.map(|v| vertices[v as usize]);
            let nf = (b - a).cross(&(c - a));
            for &v in t {
                lumen_normal[v as usize] += nf;
            }
        }
        for (v, nrm) in lumen_normal.iter().enumerate() {
            let column = vertices[v + layers * n] - vertices[v];
            if nrm.norm() > 0.0 && !(column.dot(nrm) > 0.0) {
                bad += 1;
                first_bad.get_or_insert(vertices[v]);
            }
        }
        for t in tets {
            let q = t.map(|x| vertices[x as usize]);
            if !(crate::msh::signed_volume(&q) > 0.0) {
                bad += 1;
                first_bad.get_or_insert(q[0]);
            }
        }
        first_bad.map(|at| (bad, at))
    }
}

/// Each end group's area-weighted normal, over the faces from `first_end`
/// on.
fn end_normals(
    vertices: &[Point3<f64>],
    faces: &[[u32; 3]],
    face_group: &[u32],
    first_end: usize,
) -> FxHashMap<u32, nalgebra::Vector3<f64>> {
    let mut end_normal: FxHashMap<u32, nalgebra::Vector3<f64>> = FxHashMap::default();
    for (f, &g) in faces.iter().zip(face_group).skip(first_end) {
        let [a, b, c] = f.map(|v| vertices[v as usize]);
        *end_normal.entry(g).or_insert_with(nalgebra::Vector3::zeros) += (b - a).cross(&(c - a));
    }
    end_normal
}

/// How a node of the layered wall may move when it is untangled.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Motion {
    Fixed,
    Free,
    /// Within the plane of this normal.
    InPlane(nalgebra::Vector3<f64>),
    /// Along this direction.
    Along(nalgebra::Vector3<f64>),
}

/// Move the nodes that may move until every tetrahedron's signed volume is
/// at least its `floor`, or no move helps: Gauss–Seidel sweeps over the
/// nodes of the tetrahedra below their floor, each node stepping down the
/// gradient of Σ max(0, floor − V)² / floor² over its tetrahedra (the
/// signed volume is linear in each corner), the step halved until that sum
/// falls. Returns the nodes moved.
pub fn untangle(
    vertices: &mut [Point3<f64>],
    tets: &[[u32; 4]],
    floor: &[f64],
    motion: &[Motion],
) -> usize {
    use nalgebra::Vector3;
    let nv = vertices.len();
    let (start, cells) = crate::topology::vertex_elements(nv, tets);
    let volume =
        |x: &[Point3<f64>], t: &[u32; 4]| crate::msh::signed_volume(&t.map(|v| x[v as usize]));
    let penalty = |x: &[Point3<f64>], c: usize| -> f64 {
        let d = (floor[c] - volume(x, &tets[c])) / floor[c];
        if d > 0.0 {
            d * d
        } else {
            0.0
        }
    };
    let mut moved = vec![false; nv];
    for _sweep in 0..200 {
        let below: Vec<usize> = (0..tets.len())
            .filter(|&c| volume(vertices, &tets[c]) < floor[c])
            .collect();
        let mut active: Vec<u32> = below
            .iter()
            .flat_map(|&c| tets[c])
            .filter(|&v| motion[v as usize] != Motion::Fixed)
            .collect();
        active.sort_unstable();
        active.dedup();
        if active.is_empty() {
            break;
        }
        let mut any = false;
        for &v in &active {
            let vi = v as usize;
            let around = &cells[start[vi] as usize..start[vi + 1] as usize];
            let local =
                |x: &[Point3<f64>]| around.iter().map(|&c| penalty(x, c as usize)).sum::<f64>();
            let before = local(vertices);
            if before == 0.0 {
                continue;
            }
            // gradient of the local penalty, and the shortest incident edge
            let mut g = Vector3::zeros();
            let mut h = f64::INFINITY;
            for &c in around {
                let c = c as usize;
                let t = tets[c];
                let k = t.iter().position(|&x| x == v).unwrap_or(0);
                let q = t.map(|x| vertices[x as usize]);
                for (j, o) in q.iter().enumerate() {
                    if j != k {
                        h = h.min((o - q[k]).norm());
                    }
                }
                let d = (floor[c] - crate::msh::signed_volume(&q)) / floor[c];
                if d <= 0.0 {
                    continue;
                }
                let dv = volume_gradient(&q, k);
                g += dv * (-2.0 * d / floor[c]);
            }
            match motion[vi] {
                Motion::InPlane(nrm) => g -= nrm * g.dot(&nrm),
                Motion::Along(d) => g = d * g.dot(&d),
                _ => {}
            }
            if !(g.norm() > 0.0) || !h.is_finite() {
                continue;
            }
            let dir = -g / g.norm();
            let x0 = vertices[vi];
            let mut step = 0.5 * h;
            let mut accepted = false;
            for _ in 0..10 {
                vertices[vi] = x0 + dir * step;
                if local(vertices) < before {
                    accepted = true;
                    break;
                }
                step *= 0.5;
            }
            if accepted {
                moved[vi] = true;
                any = true;
            } else {
                vertices[vi] = x0;
            }
        }
        if !any {
            break;
        }
    }
    moved.iter().filter(|m| **m).count()
}

/// ∂V/∂q_k of the signed volume V = (q1−q0)·((q2−q0)×(q3−q0))/6.
fn volume_gradient(q: &[Point3<f64>; 4], k: usize) -> nalgebra::Vector3<f64> {
    let (a, b, c) = (q[1] - q[0], q[2] - q[0], q[3] - q[0]);
    let g1 = b.cross(&c) / 6.0;
    let g2 = c.cross(&a) / 6.0;
    let g3 = a.cross(&b) / 6.0;
    match k {
        1 => g1,
        2 => g2,
        3 => g3,
        _ => -(g1 + g2 + g3),
    }
}

fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    let k = v.len() / 2;
    v.select_nth_unstable_by(k, |a, b| a.total_cmp(b));
    v[k]
}

/// The fraction of tetrahedra whose four corners all lie on boundary
/// faces, over the tetrahedra with no corner on `exclude` (the ends).
pub fn surface_corner_fraction(
    vertices: usize,
    tets: &[[u32; 4]],
    faces: &[[u32; 3]],
    exclude: &[bool],
) -> f64 {
    let mut on = vec![false; vertices];
    for f in faces {
        for &v in f {
            on[v as usize] = true;
        }
    }
    let mut counted = 0usize;
    let mut all_on = 0usize;
    for t in tets {
        if t.iter().any(|&v| exclude.get(v as usize) == Some(&true)) {
            continue;
        }
        counted += 1;
        all_on += t.iter().all(|&v| on[v as usize]) as usize;
    }
    all_on as f64 / counted.max(1) as f64
}

/// Each node's neighbours through the cells: the other corners of the
/// tetrahedra around it, sorted, without repeats.
pub fn node_neighbours(n_nodes: usize, tets: &[[u32; 4]]) -> Vec<Vec<u32>> {
    let mut nb: Vec<Vec<u32>> = vec![Vec::new(); n_nodes];
    for t in tets {
        for &a in t {
            if let Some(list) = nb.get_mut(a as usize) {
                list.extend(t.iter().copied().filter(|&b| b != a));
            }
        }
    }
    for list in &mut nb {
        list.sort_unstable();
        list.dedup();
    }
    nb
}

/// The nodes through the wall at the lumen node `start`: the path that
/// goes, edge by edge, to the neighbour off the lumen whose edge points
/// most nearly along `dir` (the wall's outward direction there: the
/// lumen's normal into the wall) until it reaches a node of
/// `serosa`, counted with both ends. `neighbours` are each node's
/// ([`node_neighbours`]). A layered wall of n layers gives n + 1; a wall
/// one cell thick, 2. None when the path turns back (no neighbour ahead)
/// before the serosa, or is longer than `vertices.len()`.
pub fn through_wall_nodes(
    vertices: &[Point3<f64>],
    neighbours: &[Vec<u32>],
    lumen: &[bool],
    serosa: &[bool],
    start: u32,
    dir: &nalgebra::Vector3<f64>,
) -> Option<usize> {
    let mut path = vec![start];
    let mut at = start;
    while serosa.get(at as usize) != Some(&true) {
        let here = vertices.get(at as usize)?;
        let best = neighbours
            .get(at as usize)?
            .iter()
            .map(|&v| {
                let d = vertices[v as usize] - here;
                (v, d.dot(dir) / d.norm().max(1e-300))
            })
            .filter(|(v, ahead)| {
                *ahead > 0.0 && lumen.get(*v as usize) != Some(&true) && !path.contains(v)
            })
            .max_by(|a, b| a.1.total_cmp(&b.1))?;
        at = best.0;
        path.push(at);
        if path.len() > vertices.len() {
            return None;
        }
    }
    Some(path.len())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::topology::EdgeMap;

    /// The offset wall of a straight tube along x (ends at x = 0 and x =
    /// the length).
    fn offset_wall(layers_check: usize) -> (Surface, Layered) {
        use crate::samples::{generate, SampleParams, Shape};
        let p = SampleParams {
            length: 6.0,
            edge: 0.5,
            ..Shape::Colon.defaults()
        };
        let mut s = generate(&p).unwrap().surface;
        let ends = crate::open::open(&mut s, &crate::open::OpenParams::default()).unwrap();
        let (w, _) = crate::thicken::thicken(
            &s,
            &ends.inlet,
            &ends.outlet,
            &crate::thicken::ThickenParams::default(),
        )
        .unwrap();
        let p = prisms(&w).expect("an offset wall is a wall of prisms");
        let l = p.layered(layers_check).unwrap();
        (w, l)
    }

    /// The lumen vertex of `w` (its first `n`) nearest x = 3, midway
    /// between the ends of [`offset_wall`]'s tube.
    fn midway(w: &Surface, n: usize) -> usize {
        (0..n)
            .min_by(|&a, &b| {
                (w.vertices[a].x - 3.0)
                    .abs()
                    .total_cmp(&(w.vertices[b].x - 3.0).abs())
            })
            .unwrap()
    }

    /// Through a layered wall of n layers, n + 1 nodes from the lumen to
    /// the serosa.
    #[test]
    fn the_path_through_a_layered_wall_meets_a_node_per_layer_and_both_surfaces() {
        for layers in [1, 3, 5] {
            let (w, l) = offset_wall(layers);
            let on = |side: &str| {
                let mut on = vec![false; l.vertices.len()];
                for (f, g) in l.faces.iter().zip(&l.face_group) {
                    if side_is(&w.groups[*g as usize], side) {
                        for &v in f {
                            on[v as usize] = true;
                        }
                    }
                }
                on
            };
            let (lumen, serosa) = (on("lumen"), on("serosa"));
            let start = midway(&w, w.vertices.len() / 2);
            let q = l.vertices[start];
            let dir = nalgebra::Vector3::new(0.0, q.y, q.z).normalize();
            let nb = node_neighbours(l.vertices.len(), &l.tets);
            assert_eq!(
                through_wall_nodes(&l.vertices, &nb, &lumen, &serosa, start as u32, &dir),
                Some(layers + 1),
                "{layers} layers"
            );
            // a direction back into the lumen finds no way through
            assert_eq!(
                through_wall_nodes(&l.vertices, &nb, &lumen, &serosa, start as u32, &-dir),
                None
            );
        }
    }

    #[test]
    fn the_layered_wall_is_closed_conforming_positive_and_fills_the_solid() {
        for layers in [1, 3] {
            let (w, l) = offset_wall(layers);
            assert_solid(&w, &l, layers);
        }
    }

    /// `l`, the wall `w` in `layers` layers, is every tetrahedron positive,
    /// conforming, closed, oriented out of the wall, and fills `w`'s solid;
    /// its lumen and serosa keep `w`'s triangles, its ends get two per ring
    /// edge and layer.
    fn assert_solid(w: &Surface, l: &Layered, layers: usize) {
        {
            // every tetrahedron positive, and their volume is the solid's
            let vol: f64 = l
                .tets
                .iter()
                .map(|t| crate::msh::signed_volume(&t.map(|v| l.vertices[v as usize])))
                .sum();
            assert!(l
                .tets
                .iter()
                .all(|t| crate::msh::signed_volume(&t.map(|v| l.vertices[v as usize])) > 0.0));
            assert!((vol - w.signed_volume()).abs() < 1e-9 * vol, "{vol}");
            // conforming: every tetrahedron face is shared by two
            // tetrahedra or is one of the boundary faces, once
            let mut count: FxHashMap<[u32; 3], usize> = FxHashMap::default();
            for t in &l.tets {
                for skip in 0..4 {
                    let mut f: Vec<u32> = (0..4).filter(|&k| k != skip).map(|k| t[k]).collect();
                    f.sort_unstable();
                    *count.entry([f[0], f[1], f[2]]).or_default() += 1;
                }
            }
            let boundary: Vec<[u32; 3]> = count
                .iter()
                .filter(|(_, &c)| c == 1)
                .map(|(f, _)| *f)
                .collect();
            assert!(count.values().all(|&c| c <= 2));
            assert_eq!(boundary.len(), l.faces.len());
            for f in &l.faces {
                let mut k = *f;
                k.sort_unstable();
                assert_eq!(count.get(&k), Some(&1), "{f:?}");
            }
            // the boundary is closed and oriented out of the wall: its
            // enclosed volume is the solid's
            let em = EdgeMap::build(&l.faces);
            assert!((0..em.len()).all(|e| em.valence(e) == 2));
            let bs = Surface::new(l.vertices.clone(), l.faces.clone());
            assert!((bs.signed_volume() - vol).abs() < 1e-9 * vol);
            // the lumen and serosa keep their triangles, the ends get two
            // per ring edge and layer
            let names: Vec<&str> = l
                .face_group
                .iter()
                .map(|&g| w.groups[g as usize].as_str())
                .collect();
            let lumen = names.iter().filter(|&&g| g == "lumen").count();
            let ends = names
                .iter()
                .filter(|&&g| g == "inlet" || g == "outlet")
                .count();
            let wall_ends = w
                .face_group
                .iter()
                .filter(|&&g| w.groups[g as usize] == "inlet" || w.groups[g as usize] == "outlet")
                .count();
            assert_eq!(lumen * 2, w.triangles.len() - wall_ends);
            assert_eq!(ends, wall_ends * layers);
        }
    }

    /// The tube's area on one side (`lumen` or `serosa`) of a wall.
    fn side_area(w: &Surface, side: &str) -> f64 {
        w.triangles
            .iter()
            .zip(&w.face_group)
            .filter(|(_, &g)| side_is(&w.groups[g as usize], side))
            .map(|(t, _)| {
                let [a, b, c] = t.map(|v| w.vertices[v as usize]);
                0.5 * (b - a).cross(&(c - a)).norm()
            })
            .sum()
    }

    #[test]
    fn narrowed_columns_meet_their_bound_and_keep_the_walls_shape() {
        let (w, _) = offset_wall(3);
        let p = prisms(&w).unwrap();
        // half the widest column's width over its thickness
        let (none, widest) = p.narrowed(f64::MAX, p.prisms());
        assert!(none.is_none());
        let bound = 0.5 * widest.aspect_before;
        let (narrowed, how) = p.narrowed(bound, 100 * p.prisms());
        let nw = narrowed.expect("columns twice as wide as the bound are narrowed");
        assert!(how.aspect_after <= bound, "{how:?}");
        assert!(!how.capped);
        let np = prisms(&nw).expect("the narrowed wall keeps thicken's layout");
        assert_eq!(np.prisms(), how.prisms_after);
        // the new vertices lie on the old faces: the same solid, the same
        // lumen and serosa, planar ends
        assert!((nw.signed_volume() - w.signed_volume()).abs() < 1e-9 * w.signed_volume());
        for side in ["lumen", "serosa"] {
            let (a, b) = (side_area(&w, side), side_area(&nw, side));
            assert!((a - b).abs() < 1e-9 * a, "{side}: {a} {b}");
        }
        for (f, &g) in nw.triangles.iter().zip(&nw.face_group) {
            let want = match nw.groups[g as usize].as_str() {
                "inlet" => 0.0,
                "outlet" => 6.0,
                _ => continue,
            };
            for &v in f {
                assert!((nw.vertices[v as usize].x - want).abs() < 1e-9);
            }
        }
        // the layered mesh of it is a conforming solid
        let l = np.layered(3).unwrap();
        assert_solid(&nw, &l, 3);
        // each pass about doubles the prisms: halving the widest took 3
        // passes, with no more than 2³ times the prisms
        assert!(how.passes <= 3, "{how:?}");
        assert!(how.prisms_after <= 8 * how.prisms_before, "{how:?}");
    }

    #[test]
    fn narrowing_stops_at_its_prism_budget_and_leaves_walls_that_meet_the_bound() {
        let (w, _) = offset_wall(3);
        let p = prisms(&w).unwrap();
        let (t, e) = p.median_thickness_and_edge();
        let (narrowed, how) = p.narrowed(0.5 * e / t, p.prisms() + 1);
        assert!(
            narrowed.is_none() && how.capped && how.passes == 0,
            "{how:?}"
        );
        let (narrowed, how) = p.narrowed(10.0 * e / t, 100 * p.prisms());
        assert!(narrowed.is_none() && !how.capped, "{how:?}");
        assert_eq!(how.prisms_after, how.prisms_before);
        let (narrowed, _) = p.narrowed(0.0, 100 * p.prisms());
        assert!(narrowed.is_none(), "0 turns it off");
    }

    #[test]
    fn three_layers_leave_no_cell_with_every_corner_on_the_surface_away_from_the_ends() {
        let (w, l) = offset_wall(3);
        let mut end = vec![false; l.vertices.len()];
        for (f, &g) in l.faces.iter().zip(&l.face_group) {
            if w.groups[g as usize] == "inlet" || w.groups[g as usize] == "outlet" {
                for &v in f {
                    end[v as usize] = true;
                }
            }
        }
        let three = surface_corner_fraction(l.vertices.len(), &l.tets, &l.faces, &end);
        assert_eq!(three, 0.0);
        let (_, one) = offset_wall(1);
        let all = surface_corner_fraction(one.vertices.len(), &one.tets, &one.faces, &[]);
        assert_eq!(all, 1.0);
    }

    #[test]
    fn the_ends_stay_planar() {
        let (w, l) = offset_wall(4);
        for name in ["inlet", "outlet"] {
            let g = w.groups.iter().position(|x| x == name).unwrap() as u32;
            let pts: Vec<Point3<f64>> = l
                .faces
                .iter()
                .zip(&l.face_group)
                .filter(|(_, &fg)| fg == g)
                .flat_map(|(f, _)| f.map(|v| l.vertices[v as usize]))
                .collect();
            // each end is a plane: every point within 1e-9 of the plane
            // through three of them
            let (a, b, c) = (pts[0], pts[1], pts[2]);
            let nrm = (b - a).cross(&(c - a)).normalize();
            assert!(pts.iter().all(|p| (p - a).dot(&nrm).abs() < 1e-9), "{name}");
            assert!(pts.len() > 12 * 4 * 2);
        }
    }

    #[test]
    fn a_wall_without_partners_is_recognised() {
        let (w, _) = offset_wall(1);
        let mut odd = w.clone();
        odd.triangles.swap(0, 1);
        assert!(matches!(prisms(&odd), Err(LayersError::NoPartners(_))));
        let mut shifted = w.clone();
        shifted.triangles[1] = [
            shifted.triangles[1][1],
            shifted.triangles[1][2],
            shifted.triangles[1][0],
        ];
        assert!(matches!(prisms(&shifted), Err(LayersError::NoPartners(_))));
    }

    /// A lumen vertex slid along the tube past its neighbours' edges (as
    /// an inward offset crumples the lumen where the serosa curves
    /// tightly) folds its prisms whatever the nodes inside the wall and on
    /// the serosa do; the lumen gives way within its tangent plane, and the
    /// wall is meshed, every cell positive.
    #[test]
    fn a_crumpled_lumen_gives_way_and_the_wall_is_meshed() {
        let (mut w, _) = offset_wall(1);
        let p = prisms(&w).unwrap();
        let n = p.n();
        let v = midway(&w, n);
        w.vertices[v].x += 0.8;
        let p = prisms(&w).unwrap();
        let l = p.layered(3).unwrap();
        for t in &l.tets {
            assert!(crate::msh::signed_volume(&t.map(|x| l.vertices[x as usize])) > 0.0);
        }
        // it moved in the tube's wall, not through it
        let r = |q: &Point3<f64>| (q.y * q.y + q.z * q.z).sqrt();
        assert!((r(&l.vertices[v]) - r(&w.vertices[v])).abs() < 0.05);
        assert!(l.moved > 0);
    }

    #[test]
    fn a_twisted_prism_is_reported_not_meshed() {
        let (mut w, _) = offset_wall(1);
        let p = prisms(&w).unwrap();
        let n = p.n();
        // push one serosa vertex, midway between the ends, back through the
        // lumen (x runs along the tube)
        let v = midway(&w, n);
        let d = w.vertices[v + n] - w.vertices[v];
        w.vertices[v + n] = w.vertices[v] - d * 2.0;
        let p = prisms(&w).unwrap();
        assert!(matches!(p.layered(3), Err(LayersError::Inverted { .. })));
    }
}
