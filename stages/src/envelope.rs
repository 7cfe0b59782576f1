//! The serosa as a level set: the surface at distance t from the lumen, on
//! the wall's side of it.
//!
//! A vertex-normal offset folds where the lumen turns back on itself (thin
//! haustral folds, clefts, fins, bridges where the segmentation fused two
//! sides of the wall). The set of points outside the lumen cavity within t
//! of the lumen surface has none of these problems: it fills folds thinner
//! than 2t with wall, and its boundary never crosses itself. Here that
//! boundary is extracted from a grid:
//!
//! 1. the exact distance d to the lumen at grid nodes within t + 2h of it
//!    (parry's BVH), h the grid spacing;
//! 2. which nodes farther away lie inside the cavity: a flood fill from the
//!    grid's border through nodes farther than h/2 from the lumen and from
//!    the two end discs that close it (a grid step that crosses the closed
//!    surface always has an end within h/2 of it, so the fill cannot leak);
//! 3. marching tetrahedra (six per cell, Freudenthal split) on
//!    f = t − d outside and f > 0 inside, giving a closed, oriented,
//!    manifold surface round the whole organ;
//! 4. its largest piece, remeshed isotropically (the tool's remesher) to the
//!    lumen's edge length, and cut with the two end planes, which leaves
//!    planar rings in the lumen rings' planes.
//!
//! [`thicken_by_distance`] joins the lumen, that serosa and two planar
//! annuli (zipped between the two rings of each end) into the wall solid.

use crate::mesh::Surface;
use crate::open::TubeEnd;
use crate::thicken::{measured_thickness, verify, ThickenError, ThickenReport};
use crate::topology::{boundary_loops, face_components, EdgeMap};
use nalgebra::{Point3, Vector3};
use parry3d_f64::math::Point as PPoint;
use parry3d_f64::query::PointQueryWithLocation;
use parry3d_f64::shape::TriMesh;
use rayon::prelude::*;
use rustc_hash::FxHashMap;
use std::collections::VecDeque;

/// Grid nodes allowed at most (memory: about 13 bytes each).
const MAX_NODES: usize = 60_000_000;

/// What the level-set build measured.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct EnvelopeStats {
    pub grid_spacing_cm: f64,
    pub grid_nodes: usize,
    pub band_nodes: usize,
    /// Pieces of the level set other than the organ's (dropped).
    pub pieces_dropped: usize,
    pub serosa_triangles: usize,
}

/// The wall solid between the lumen `s` and the surface at distance
/// `thickness` outside it; `spacing` is the grid step (0: a third of the
/// thickness). Groups as [`crate::thicken::thicken`] makes them.
pub fn thicken_by_distance(
    s: &Surface,
    inlet: &TubeEnd,
    outlet: &TubeEnd,
    thickness: f64,
    spacing: f64,
) -> Result<(Surface, ThickenReport, EnvelopeStats), ThickenError> {
    if !(thickness > 0.0 && thickness.is_finite()) {
        return Err(ThickenError::BadThickness(thickness));
    }
    let h = if spacing > 0.0 { spacing } else { thickness / 3.0 };
    let (mut serosa, mut stats) = level_set(s, inlet, outlet, thickness, h)?;
    let target = s.mean_edge_length();
    crate::repair::remesh(&mut serosa, target, 5);
    // the remesher can fold a few faces over at the level set's creases
    let (left, _, _) = crate::repair::untangle(&mut serosa);
    if let Some(&(f, _)) = left.first() {
        let q = serosa.triangle_points(f)[0];
        return Err(ThickenError::Invalid(format!(
            "the serosa level set folds over itself near ({:.2}, {:.2}, {:.2}) cm after remeshing; try a finer grid (`--set thicken.grid=`)",
            q.x, q.y, q.z
        )));
    }
    let mut rings = Vec::new();
    for (e, name) in [(inlet, "inlet"), (outlet, "outlet")] {
        let c = Point3::from(e.centre);
        let n = Vector3::from(e.normal);
        // the cap the level set puts round this end: beyond the plane, near
        // the axis (other parts of the organ may reach farther along n)
        let reach = e.radius + thickness + 2.0 * h;
        let tip = (0..serosa.vertices.len())
            .filter(|&v| {
                let d = serosa.vertices[v] - c;
                let along = d.dot(&n);
                along > 0.0 && along < 2.0 * thickness + 3.0 * h && (d - n * along).norm() < reach
            })
            .max_by(|&a, &b| {
                (serosa.vertices[a] - c)
                    .dot(&n)
                    .total_cmp(&(serosa.vertices[b] - c).dot(&n))
            })
            .ok_or_else(|| {
                ThickenError::Invalid(format!("the serosa level set has no cap beyond the {name} plane"))
            })?;
        let region = 2.0 * (e.radius + thickness);
        let (ring, _) = crate::open::plane_cut(&mut serosa, c, n, region, tip as u32, name)
            .map_err(|err| {
                ThickenError::Invalid(format!(
                    "cutting the serosa level set at the {name} plane: {err}"
                ))
            })?;
        rings.push(ring);
    }
    // ring vertex ids survive compaction only through the remap
    let remap = compact(&mut serosa);
    for r in &mut rings {
        for v in r.iter_mut() {
            *v = remap[*v as usize];
        }
    }
    stats.serosa_triangles = serosa.triangles.len();
    let wall = assemble(s, &serosa, inlet, outlet, &rings[0], &rings[1])?;
    verify(&wall)?;
    let th = measured_thickness(&wall);
    let (mut lo, mut hi, mut sum) = (f64::INFINITY, 0.0f64, 0.0);
    let mut at = Point3::origin();
    for (q, d) in &th {
        if *d < lo {
            lo = *d;
            at = *q;
        }
        hi = hi.max(*d);
        sum += d;
    }
    let limited = th.iter().filter(|(_, d)| *d < 0.95 * thickness).count();
    let report = ThickenReport {
        target_thickness_cm: thickness,
        min_thickness_cm: lo,
        thinnest_at: [at.x, at.y, at.z],
        max_thickness_cm: hi,
        mean_thickness_cm: sum / th.len().max(1) as f64,
        limited_vertices: limited,
        volume_cm3: wall.signed_volume(),
        triangles: wall.triangles.len(),
        groups: wall
            .groups
            .iter()
            .cloned()
            .zip(wall.group_face_counts())
            .collect(),
    };
    Ok((wall, report, stats))
}

fn parry_mesh(vertices: &[Point3<f64>], triangles: Vec<[u32; 3]>) -> Result<TriMesh, ThickenError> {
    let v: Vec<PPoint<f64>> = vertices
        .iter()
        .map(|p| PPoint::new(p.x, p.y, p.z))
        .collect();
    TriMesh::new(v, triangles)
        .map_err(|e| ThickenError::Invalid(format!("cannot index the surface: {e:?}")))
}

/// Fan triangles closing an end ring (for the inside test only).
fn disc(s: &Surface, e: &TubeEnd, vertices: &mut Vec<Point3<f64>>, tris: &mut Vec<[u32; 3]>) {
    let c = vertices.len() as u32;
    vertices.push(Point3::from(e.centre));
    let k = e.ring.len();
    for i in 0..k {
        let (a, b) = (e.ring[i], e.ring[(i + 1) % k]);
        let base = vertices.len() as u32;
        vertices.push(s.vertices[a as usize]);
        vertices.push(s.vertices[b as usize]);
        tris.push([c, base, base + 1]);
    }
}

/// The closed level set f = 0 round the organ (before remeshing and
/// cutting).
fn level_set(
    s: &Surface,
    inlet: &TubeEnd,
    outlet: &TubeEnd,
    t: f64,
    h0: f64,
) -> Result<(Surface, EnvelopeStats), ThickenError> {
    let bb = s
        .bounding_box()
        .ok_or_else(|| ThickenError::Invalid("empty surface".into()))?;
    let margin = t + 3.0 * h0;
    let lo = bb.min - Vector3::repeat(margin);
    let ext = bb.max - bb.min + Vector3::repeat(2.0 * margin);
    // coarsen the grid if it would be too large
    let mut h = h0;
    let dims = |h: f64| {
        [
            (ext.x / h).ceil() as usize + 1,
            (ext.y / h).ceil() as usize + 1,
            (ext.z / h).ceil() as usize + 1,
        ]
    };
    while dims(h).iter().product::<usize>() > MAX_NODES {
        h *= 1.25;
    }
    let [nx, ny, nz] = dims(h);
    let n = nx * ny * nz;
    let node = |i: usize, j: usize, k: usize| i + nx * (j + ny * k);
    let pos = |id: usize| {
        let (i, r) = (id % nx, id / nx);
        let (j, k) = (r % ny, r / ny);
        PPoint::new(
            lo.x + i as f64 * h,
            lo.y + j as f64 * h,
            lo.z + k as f64 * h,
        )
    };
    let lumen = parry_mesh(&s.vertices, s.triangles.clone())?;
    let (mut dv, mut dt) = (Vec::new(), Vec::new());
    disc(s, inlet, &mut dv, &mut dt);
    disc(s, outlet, &mut dv, &mut dt);
    let discs = parry_mesh(&dv, dt)?;
    let band = t + 2.0 * h;
    let barrier = 0.51 * h;
    // distance to the lumen within the band (NaN beyond), and whether the
    // node is a barrier for the flood fill
    let (dist, wall): (Vec<f32>, Vec<bool>) = (0..n)
        .into_par_iter()
        .map(|id| {
            let p = pos(id);
            let d = lumen
                .project_local_point_and_get_location_with_max_dist(&p, false, band)
                .map(|(pr, _)| (pr.point - p).norm())
                .unwrap_or(f64::NAN);
            let near_disc = discs
                .project_local_point_and_get_location_with_max_dist(&p, false, barrier)
                .is_some();
            (d as f32, near_disc || d <= barrier)
        })
        .unzip();
    // flood the outside from the grid's border
    let mut outside = vec![false; n];
    let mut queue = VecDeque::new();
    for k in 0..nz {
        for j in 0..ny {
            for i in 0..nx {
                if i == 0 || j == 0 || k == 0 || i == nx - 1 || j == ny - 1 || k == nz - 1 {
                    let id = node(i, j, k);
                    if !wall[id] && !outside[id] {
                        outside[id] = true;
                        queue.push_back(id);
                    }
                }
            }
        }
    }
    while let Some(id) = queue.pop_front() {
        let (i, r) = (id % nx, id / nx);
        let (j, k) = (r % ny, r / ny);
        let mut visit = |m: usize| {
            if !wall[m] && !outside[m] {
                outside[m] = true;
                queue.push_back(m);
            }
        };
        if i > 0 {
            visit(id - 1);
        }
        if i + 1 < nx {
            visit(id + 1);
        }
        if j > 0 {
            visit(id - nx);
        }
        if j + 1 < ny {
            visit(id + nx);
        }
        if k > 0 {
            visit(id - nx * ny);
        }
        if k + 1 < nz {
            visit(id + nx * ny);
        }
    }
    // f > 0 inside the organ (cavity, or within t of the lumen)
    let snap = 0.02 * h;
    let f: Vec<f32> = (0..n)
        .into_par_iter()
        .map(|id| {
            let d = dist[id] as f64;
            let v = if d.is_nan() {
                if outside[id] {
                    -(band - t)
                } else {
                    band
                }
            } else if d <= t || !outside[id] {
                // near the lumen either side, or in the cavity
                if outside[id] {
                    t - d
                } else {
                    t + d
                }
            } else {
                t - d
            };
            let v = if v.abs() < snap {
                if v < 0.0 {
                    -snap
                } else {
                    snap
                }
            } else {
                v
            };
            v as f32
        })
        .collect();
    let band_nodes = dist.iter().filter(|d| !d.is_nan()).count();
    drop(dist);
    drop(wall);
    // marching tetrahedra
    const CORNERS: [[usize; 3]; 8] = [
        [0, 0, 0],
        [1, 0, 0],
        [0, 1, 0],
        [1, 1, 0],
        [0, 0, 1],
        [1, 0, 1],
        [0, 1, 1],
        [1, 1, 1],
    ];
    // the six tets along the main diagonal 0–7
    const TETS: [[usize; 4]; 6] = [
        [0, 1, 3, 7],
        [0, 3, 2, 7],
        [0, 2, 6, 7],
        [0, 6, 4, 7],
        [0, 4, 5, 7],
        [0, 5, 1, 7],
    ];
    let mut vertices: Vec<Point3<f64>> = Vec::new();
    let mut key: FxHashMap<(usize, usize), u32> = FxHashMap::default();
    let mut triangles: Vec<[u32; 3]> = Vec::new();
    let point_on = |a: usize, b: usize, f: &[f32]| {
        let (fa, fb) = (f[a] as f64, f[b] as f64);
        let w = fa / (fa - fb);
        let (pa, pb) = (pos(a), pos(b));
        Point3::new(
            pa.x + (pb.x - pa.x) * w,
            pa.y + (pb.y - pa.y) * w,
            pa.z + (pb.z - pa.z) * w,
        )
    };
    for k in 0..nz - 1 {
        for j in 0..ny - 1 {
            for i in 0..nx - 1 {
                let c: [usize; 8] =
                    CORNERS.map(|[a, b, d]| node(i + a, j + b, k + d));
                let pos_count = c.iter().filter(|&&id| f[id] > 0.0).count();
                if pos_count == 0 || pos_count == 8 {
                    continue;
                }
                for tet in TETS {
                    let v = tet.map(|q| c[q]);
                    let inside: Vec<usize> = v.iter().copied().filter(|&id| f[id] > 0.0).collect();
                    let outs: Vec<usize> = v.iter().copied().filter(|&id| f[id] <= 0.0).collect();
                    if inside.is_empty() || outs.is_empty() {
                        continue;
                    }
                    let mut edge_vertex = |a: usize, b: usize| -> u32 {
                        let kk = if a < b { (a, b) } else { (b, a) };
                        *key.entry(kk).or_insert_with(|| {
                            vertices.push(point_on(kk.0, kk.1, &f));
                            (vertices.len() - 1) as u32
                        })
                    };
                    let mut tris: Vec<[u32; 3]> = Vec::new();
                    match (inside.len(), outs.len()) {
                        (1, 3) => tris.push([
                            edge_vertex(inside[0], outs[0]),
                            edge_vertex(inside[0], outs[1]),
                            edge_vertex(inside[0], outs[2]),
                        ]),
                        (3, 1) => tris.push([
                            edge_vertex(outs[0], inside[0]),
                            edge_vertex(outs[0], inside[1]),
                            edge_vertex(outs[0], inside[2]),
                        ]),
                        _ => {
                            // a quad: in0–out0, in0–out1, in1–out1, in1–out0
                            let a = edge_vertex(inside[0], outs[0]);
                            let b = edge_vertex(inside[0], outs[1]);
                            let cc = edge_vertex(inside[1], outs[1]);
                            let d = edge_vertex(inside[1], outs[0]);
                            tris.push([a, b, cc]);
                            tris.push([a, cc, d]);
                        }
                    }
                    // orient each triangle to face out of the organ
                    let centre = |ids: &[usize]| {
                        let mut q = Vector3::zeros();
                        for &id in ids {
                            q += pos(id).coords;
                        }
                        q / ids.len() as f64
                    };
                    let outward = centre(&outs) - centre(&inside);
                    for tr in tris {
                        let [p0, p1, p2] = tr.map(|x| vertices[x as usize]);
                        let nrm = (p1 - p0).cross(&(p2 - p0));
                        if tr[0] == tr[1] || tr[1] == tr[2] || tr[0] == tr[2] {
                            continue;
                        }
                        triangles.push(if nrm.dot(&outward) < 0.0 {
                            [tr[0], tr[2], tr[1]]
                        } else {
                            tr
                        });
                    }
                }
            }
        }
    }
    let mut surf = Surface::new(vertices, triangles);
    // keep the largest piece
    let em = EdgeMap::build(&surf.triangles);
    let (comp, nc) = face_components(&em, surf.triangles.len());
    let mut size = vec![0usize; nc];
    for &c in &comp {
        size[c as usize] += 1;
    }
    let big = (0..nc).max_by_key(|&c| size[c]).unwrap_or(0) as u32;
    let keep: Vec<bool> = comp.iter().map(|&c| c == big).collect();
    surf.retain_faces(&keep);
    surf.remove_unused_vertices();
    if !boundary_loops(&surf.triangles).is_empty() {
        return Err(ThickenError::Invalid(
            "the serosa level set is not closed (the grid does not hold the organ)".into(),
        ));
    }
    Ok((
        surf,
        EnvelopeStats {
            grid_spacing_cm: h,
            grid_nodes: n,
            band_nodes,
            pieces_dropped: nc.saturating_sub(1),
            serosa_triangles: 0,
        },
    ))
}

/// Drop unused vertices; returns old → new ids (u32::MAX for dropped).
fn compact(s: &mut Surface) -> Vec<u32> {
    let mut remap = vec![u32::MAX; s.vertices.len()];
    let mut vertices = Vec::new();
    for t in s.triangles.iter_mut() {
        for v in t.iter_mut() {
            if remap[*v as usize] == u32::MAX {
                remap[*v as usize] = vertices.len() as u32;
                vertices.push(s.vertices[*v as usize]);
            }
            *v = remap[*v as usize];
        }
    }
    s.vertices = vertices;
    remap
}

/// The wall: lumen faces (reversed, facing into the lumen), serosa faces,
/// and an annulus at each end zipped between the lumen's and the serosa's
/// rings.
fn assemble(
    s: &Surface,
    serosa: &Surface,
    inlet: &TubeEnd,
    outlet: &TubeEnd,
    serosa_inlet: &[u32],
    serosa_outlet: &[u32],
) -> Result<Surface, ThickenError> {
    let nv = s.vertices.len() as u32;
    let mut vertices = s.vertices.clone();
    vertices.extend_from_slice(&serosa.vertices);
    let painted = s.groups.len() > 1;
    let mut groups: Vec<String> = vec![
        "lumen".into(),
        "serosa".into(),
        "inlet".into(),
        "outlet".into(),
    ];
    let mut group_id = |name: String| -> u32 {
        match groups.iter().position(|g| *g == name) {
            Some(i) => i as u32,
            None => {
                groups.push(name);
                (groups.len() - 1) as u32
            }
        }
    };
    let mut triangles = Vec::new();
    let mut face_group = Vec::new();
    for (f, t) in s.triangles.iter().enumerate() {
        triangles.push([t[0], t[2], t[1]]);
        face_group.push(if painted {
            group_id(format!("lumen/{}", s.groups[s.face_group[f] as usize]))
        } else {
            0
        });
    }
    // a serosa face takes the painted group of the lumen face nearest it
    let nearest_lumen_face: Vec<u32> = if painted {
        let m = parry_mesh(&s.vertices, s.triangles.clone())?;
        serosa
            .triangles
            .par_iter()
            .map(|t| {
                let c = (serosa.vertices[t[0] as usize].coords
                    + serosa.vertices[t[1] as usize].coords
                    + serosa.vertices[t[2] as usize].coords)
                    / 3.0;
                m.project_local_point_and_get_location(&PPoint::from(c), false)
                    .1
                     .0
            })
            .collect()
    } else {
        vec![]
    };
    for (f, t) in serosa.triangles.iter().enumerate() {
        triangles.push([t[0] + nv, t[1] + nv, t[2] + nv]);
        face_group.push(if painted {
            let lf = nearest_lumen_face[f] as usize;
            group_id(format!("serosa/{}", s.groups[s.face_group[lf] as usize]))
        } else {
            1
        });
    }
    for (e, outer, g) in [(inlet, serosa_inlet, 2u32), (outlet, serosa_outlet, 3u32)] {
        let outer: Vec<u32> = outer.iter().map(|&v| v + nv).collect();
        for tr in zip_annulus(&vertices, e, &e.ring, &outer)? {
            triangles.push(tr);
            face_group.push(g);
        }
    }
    let mut wall = Surface {
        vertices,
        triangles,
        face_group,
        groups,
    };
    wall.remove_unused_vertices();
    Ok(wall)
}

/// Triangulate the planar annulus between an inner and an outer ring of the
/// same plane, facing along the end's normal (out of the tube): both rings
/// are ordered by angle round the centre and merged.
fn zip_annulus(
    vertices: &[Point3<f64>],
    e: &TubeEnd,
    inner: &[u32],
    outer: &[u32],
) -> Result<Vec<[u32; 3]>, ThickenError> {
    let c = Point3::from(e.centre);
    let n = Vector3::from(e.normal);
    let u = {
        let a = if n.x.abs() < 0.9 {
            Vector3::x()
        } else {
            Vector3::y()
        };
        (a - n * a.dot(&n)).normalize()
    };
    let w = n.cross(&u);
    let angle = |v: u32| {
        let d = vertices[v as usize] - c;
        d.dot(&w).atan2(d.dot(&u))
    };
    // counter-clockwise about n, starting at the smallest angle, unwrapped
    let order = |ring: &[u32]| -> Result<(Vec<u32>, Vec<f64>), ThickenError> {
        let mut r: Vec<u32> = ring.to_vec();
        let area: f64 = (0..r.len())
            .map(|i| {
                let a = vertices[r[i] as usize] - c;
                let b = vertices[r[(i + 1) % r.len()] as usize] - c;
                a.cross(&b).dot(&n)
            })
            .sum();
        if area < 0.0 {
            r.reverse();
        }
        let start = (0..r.len())
            .min_by(|&a, &b| {
                angle(r[a])
                    .rem_euclid(std::f64::consts::TAU)
                    .total_cmp(&angle(r[b]).rem_euclid(std::f64::consts::TAU))
            })
            .unwrap_or(0);
        r.rotate_left(start);
        let mut a: Vec<f64> = Vec::with_capacity(r.len());
        let mut prev = angle(r[0]).rem_euclid(std::f64::consts::TAU);
        a.push(prev);
        for &v in &r[1..] {
            let mut x = angle(v);
            while x < prev - std::f64::consts::PI {
                x += std::f64::consts::TAU;
            }
            while x > prev + std::f64::consts::PI {
                x -= std::f64::consts::TAU;
            }
            if x < prev {
                return Err(ThickenError::Invalid(format!(
                    "the {} end's rings are not star-shaped about its centre; the annulus cannot be zipped",
                    if e.kind.is_empty() { "an" } else { &e.kind }
                )));
            }
            a.push(x);
            prev = x;
        }
        Ok((r, a))
    };
    let (ri, ai) = order(inner)?;
    let (ro, ao) = order(outer)?;
    let (ni, no) = (ri.len(), ro.len());
    let next = |a: &[f64], i: usize| {
        if i + 1 < a.len() {
            a[i + 1]
        } else {
            a[0] + std::f64::consts::TAU
        }
    };
    // both sequences start near angle 0; the outer one may start before or
    // after the inner one, so begin with the outer vertex nearest in angle
    let mut tris = Vec::with_capacity(ni + no);
    let (mut i, mut j) = (0usize, 0usize);
    while i < ni || j < no {
        let ai_next = if i < ni { next(&ai, i) } else { f64::INFINITY };
        let ao_next = if j < no { next(&ao, j) } else { f64::INFINITY };
        let (a, b) = (ri[i % ni], ro[j % no]);
        if ai_next <= ao_next {
            tris.push([a, ri[(i + 1) % ni], b]);
            i += 1;
        } else {
            tris.push([a, ro[(j + 1) % no], b]);
            j += 1;
        }
    }
    // face along n (out of the tube)
    for t in tris.iter_mut() {
        let [p0, p1, p2] = t.map(|x| vertices[x as usize]);
        if (p1 - p0).cross(&(p2 - p0)).dot(&n) < 0.0 {
            t.swap(1, 2);
        }
    }
    Ok(tris)
}
