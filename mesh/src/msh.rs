//! gmsh `.msh` 4.1 (ASCII) reading into a tetrahedral mesh with tagged
//! boundary faces, and the quality measures a volume mesh is judged by.

use nalgebra::Point3;
use rustc_hash::FxHashMap;
use serde::Serialize;

/// A tetrahedral mesh with physical groups.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TetMesh {
    pub vertices: Vec<Point3<f64>>,
    pub tets: Vec<[u32; 4]>,
    /// Physical volume tag of each tet (0 when none).
    pub tet_tag: Vec<u32>,
    /// Boundary triangles and the physical surface tags of their entity.
    pub faces: Vec<[u32; 3]>,
    pub face_tags: Vec<Vec<u32>>,
    /// Physical groups: (dimension, tag, name).
    pub physical: Vec<(u32, u32, String)>,
}

/// gmsh 4.1's `$Nodes` section (one block, tags 1…n, in the volume
/// entity 1) and the head of `$Elements` for `blocks` blocks of
/// `elements` elements in all (tags 1…elements).
pub(crate) fn write_nodes_and_elements_header(
    mut w: impl std::io::Write,
    vertices: &[Point3<f64>],
    blocks: usize,
    elements: usize,
) -> std::io::Result<()> {
    let n = vertices.len();
    writeln!(w, "$Nodes\n1 {n} 1 {n}\n3 1 0 {n}")?;
    for i in 1..=n {
        writeln!(w, "{i}")?;
    }
    for p in vertices {
        writeln!(w, "{} {} {}", p.x, p.y, p.z)?;
    }
    writeln!(w, "$EndNodes")?;
    writeln!(w, "$Elements\n{blocks} {elements} 1 {elements}")
}

impl TetMesh {
    /// Every node on a boundary face, sorted.
    pub fn boundary_nodes(&self) -> Vec<u32> {
        let mut v: Vec<u32> = self.faces.iter().flatten().copied().collect();
        v.sort_unstable();
        v.dedup();
        v
    }

    /// The tag of the physical surface called `name`.
    pub fn surface_tag(&self, name: &str) -> Option<u32> {
        self.physical
            .iter()
            .find(|(d, _, n)| *d == 2 && n == name)
            .map(|&(_, t, _)| t)
    }

    /// Dirichlet data for a 0-to-1 harmonic field: every node of group
    /// `zero` at 0, every node of group `one` at 1 (a node in both takes 1).
    pub fn dirichlet_0_1(&self, zero: &str, one: &str) -> Vec<(u32, f64)> {
        let mut bc: Vec<(u32, f64)> = self
            .group_nodes(zero)
            .into_iter()
            .map(|v| (v, 0.0))
            .collect();
        bc.extend(self.group_nodes(one).into_iter().map(|v| (v, 1.0)));
        bc
    }

    /// The tetrahedron each boundary face belongs to (None for a face that
    /// is not a face of any tetrahedron).
    pub fn boundary_face_cells(&self) -> Vec<Option<u32>> {
        let mut of: FxHashMap<[u32; 3], u32> = FxHashMap::default();
        for f in &self.faces {
            let mut k = *f;
            k.sort_unstable();
            of.insert(k, u32::MAX);
        }
        for (c, t) in self.tets.iter().enumerate() {
            for k in 0..4 {
                let mut f = [t[(k + 1) % 4], t[(k + 2) % 4], t[(k + 3) % 4]];
                f.sort_unstable();
                if let Some(slot) = of.get_mut(&f) {
                    *slot = c as u32;
                }
            }
        }
        self.faces
            .iter()
            .map(|f| {
                let mut k = *f;
                k.sort_unstable();
                of.get(&k).copied().filter(|&c| c != u32::MAX)
            })
            .collect()
    }

    /// Nodes of the faces in physical surface `name`, sorted (empty when
    /// there is no such group).
    pub fn group_nodes(&self, name: &str) -> Vec<u32> {
        let Some(tag) = self.surface_tag(name) else {
            return Vec::new();
        };
        let mut v: Vec<u32> = self
            .faces
            .iter()
            .zip(&self.face_tags)
            .filter(|(_, t)| t.contains(&tag))
            .flat_map(|(f, _)| f.iter().copied())
            .collect();
        v.sort_unstable();
        v.dedup();
        v
    }
}

impl TetMesh {
    /// gmsh 4.1 ASCII, as gmsh writes a discrete mesh: one surface entity
    /// per set of physical tags (in order of first use; faces with the same
    /// set are written together, so [`parse`] gives them back grouped that
    /// way), one volume entity per volume tag, every node in one block on
    /// the first volume.
    pub fn write_msh(&self, mut w: impl std::io::Write) -> std::io::Result<()> {
        writeln!(w, "$MeshFormat\n4.1 0 8\n$EndMeshFormat")?;
        writeln!(w, "$PhysicalNames\n{}", self.physical.len())?;
        // in gmsh's own order: by dimension, then tag
        let mut physical: Vec<&(u32, u32, String)> = self.physical.iter().collect();
        physical.sort_by_key(|(dim, tag, _)| (*dim, *tag));
        for (dim, tag, name) in physical {
            writeln!(w, "{dim} {tag} \"{name}\"")?;
        }
        writeln!(w, "$EndPhysicalNames")?;
        // (tag set, members) in order of first use
        fn sets<T: Clone + PartialEq>(keys: impl Iterator<Item = T>) -> Vec<(T, Vec<usize>)> {
            let mut out: Vec<(T, Vec<usize>)> = Vec::new();
            for (i, k) in keys.enumerate() {
                match out.iter_mut().find(|(s, _)| *s == k) {
                    Some((_, m)) => m.push(i),
                    None => out.push((k, vec![i])),
                }
            }
            out
        }
        let sur = sets(self.face_tags.iter().cloned());
        let vol = sets((0..self.tets.len()).map(|c| self.tet_tag.get(c).copied().unwrap_or(0)));
        let bbox = |nodes: &mut dyn Iterator<Item = u32>| {
            let mut b = [
                f64::INFINITY,
                f64::INFINITY,
                f64::INFINITY,
                -f64::INFINITY,
                -f64::INFINITY,
                -f64::INFINITY,
            ];
            for v in nodes {
                let p = self.vertices[v as usize];
                for k in 0..3 {
                    b[k] = b[k].min(p[k]);
                    b[k + 3] = b[k + 3].max(p[k]);
                }
            }
            format!("{} {} {} {} {} {}", b[0], b[1], b[2], b[3], b[4], b[5])
        };
        writeln!(w, "$Entities\n0 0 {} {}", sur.len(), vol.len())?;
        for (k, (tags, members)) in sur.iter().enumerate() {
            let b = bbox(&mut members.iter().flat_map(|&f| self.faces[f]));
            let t: String = tags.iter().map(|x| format!(" {x}")).collect();
            writeln!(w, "{} {b} {}{t} 0", k + 1, tags.len())?;
        }
        let bounding: String = (1..=sur.len()).map(|s| format!(" {s}")).collect();
        for (k, (tag, members)) in vol.iter().enumerate() {
            let b = bbox(&mut members.iter().flat_map(|&c| self.tets[c]));
            let t = if *tag > 0 {
                format!("1 {tag}")
            } else {
                "0".to_string()
            };
            writeln!(w, "{} {b} {t} {}{bounding}", k + 1, sur.len())?;
        }
        writeln!(w, "$EndEntities")?;
        crate::msh::write_nodes_and_elements_header(
            &mut w,
            &self.vertices,
            vol.len() + sur.len(),
            self.tets.len() + self.faces.len(),
        )?;
        let mut id = 0usize;
        for (k, (_, members)) in vol.iter().enumerate() {
            writeln!(w, "3 {} 4 {}", k + 1, members.len())?;
            for &c in members {
                id += 1;
                let t = self.tets[c];
                writeln!(
                    w,
                    "{id} {} {} {} {}",
                    t[0] + 1,
                    t[1] + 1,
                    t[2] + 1,
                    t[3] + 1
                )?;
            }
        }
        for (k, (_, members)) in sur.iter().enumerate() {
            writeln!(w, "2 {} 2 {}", k + 1, members.len())?;
            for &f in members {
                id += 1;
                let t = self.faces[f];
                writeln!(w, "{id} {} {} {}", t[0] + 1, t[1] + 1, t[2] + 1)?;
            }
        }
        writeln!(w, "$EndElements")
    }
}

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum MshError {
    #[error("line {line}: {msg}")]
    Syntax { line: usize, msg: String },
    #[error("missing section ${0}")]
    Missing(&'static str),
    #[error("unsupported mesh format {0} (need 4.1 ASCII)")]
    Version(String),
}

struct Lines<'a> {
    it: std::iter::Enumerate<std::str::Lines<'a>>,
    line: usize,
}

impl<'a> Lines<'a> {
    fn next(&mut self) -> Option<&'a str> {
        let (i, l) = self.it.next()?;
        self.line = i + 1;
        Some(l)
    }
    fn err(&self, msg: impl Into<String>) -> MshError {
        MshError::Syntax {
            line: self.line,
            msg: msg.into(),
        }
    }
    fn nums<T: std::str::FromStr>(&mut self, what: &str) -> Result<Vec<T>, MshError> {
        let l = self
            .next()
            .ok_or_else(|| self.err(format!("file ends inside {what}")))?;
        l.split_whitespace()
            .map(|t| {
                t.parse::<T>()
                    .map_err(|_| self.err(format!("bad number `{t}` in {what}")))
            })
            .collect()
    }
}

fn get<T: Copy>(v: &[T], i: usize, l: &Lines, what: &str) -> Result<T, MshError> {
    v.get(i)
        .copied()
        .ok_or_else(|| l.err(format!("short line in {what}")))
}

pub fn parse(text: &str) -> Result<TetMesh, MshError> {
    let mut l = Lines {
        it: text.lines().enumerate(),
        line: 0,
    };
    let mut m = TetMesh::default();
    // entity (dim, tag) → physical tags
    let mut entity_phys: FxHashMap<(u32, u32), Vec<u32>> = FxHashMap::default();
    let mut node_index: FxHashMap<u64, u32> = FxHashMap::default();
    let mut seen_format = false;
    let mut seen_elements = false;
    while let Some(line) = l.next() {
        match line.trim() {
            "$MeshFormat" => {
                let v: Vec<String> = l.nums("$MeshFormat")?;
                if v.first().map(|s| s.as_str()) != Some("4.1")
                    || v.get(1).map(|s| s.as_str()) != Some("0")
                {
                    return Err(MshError::Version(v.join(" ")));
                }
                seen_format = true;
            }
            "$PhysicalNames" => {
                let n: Vec<usize> = l.nums("$PhysicalNames")?;
                for _ in 0..get(&n, 0, &l, "$PhysicalNames")? {
                    let row = l
                        .next()
                        .ok_or_else(|| l.err("file ends in $PhysicalNames"))?;
                    let mut parts = row.splitn(3, ' ');
                    let dim: u32 = parts
                        .next()
                        .and_then(|x| x.parse().ok())
                        .ok_or_else(|| l.err("bad dimension"))?;
                    let tag: u32 = parts
                        .next()
                        .and_then(|x| x.parse().ok())
                        .ok_or_else(|| l.err("bad tag"))?;
                    let name = parts
                        .next()
                        .unwrap_or("")
                        .trim()
                        .trim_matches('"')
                        .to_string();
                    m.physical.push((dim, tag, name));
                }
            }
            "$Entities" => {
                let c: Vec<usize> = l.nums("$Entities")?;
                let counts = [
                    get(&c, 0, &l, "$Entities")?,
                    get(&c, 1, &l, "$Entities")?,
                    get(&c, 2, &l, "$Entities")?,
                    get(&c, 3, &l, "$Entities")?,
                ];
                for (dim, &count) in counts.iter().enumerate() {
                    for _ in 0..count {
                        let v: Vec<f64> = l.nums("$Entities")?;
                        let tag = get(&v, 0, &l, "$Entities")? as u32;
                        // points: tag x y z nphys phys…; others: tag 6×bbox nphys phys…
                        let at = if dim == 0 { 4 } else { 7 };
                        let np = get(&v, at, &l, "$Entities")? as usize;
                        let phys: Vec<u32> = (0..np)
                            .map(|k| get(&v, at + 1 + k, &l, "$Entities").map(|x| x as u32))
                            .collect::<Result<_, _>>()?;
                        entity_phys.insert((dim as u32, tag), phys);
                    }
                }
            }
            "$Nodes" => {
                let h: Vec<u64> = l.nums("$Nodes")?;
                let blocks = get(&h, 0, &l, "$Nodes")?;
                let total = get(&h, 1, &l, "$Nodes")? as usize;
                m.vertices.reserve(total.min(1 << 26));
                for _ in 0..blocks {
                    let b: Vec<u64> = l.nums("$Nodes block")?;
                    let parametric = get(&b, 2, &l, "$Nodes block")?;
                    let n = get(&b, 3, &l, "$Nodes block")? as usize;
                    let mut tags = Vec::with_capacity(n.min(1 << 24));
                    for _ in 0..n {
                        let t: Vec<u64> = l.nums("node tags")?;
                        tags.push(get(&t, 0, &l, "node tags")?);
                    }
                    for tag in tags {
                        let x: Vec<f64> = l.nums("node coordinates")?;
                        if parametric != 0 && x.len() < 3 {
                            return Err(l.err("short node line"));
                        }
                        let p = Point3::new(
                            get(&x, 0, &l, "node")?,
                            get(&x, 1, &l, "node")?,
                            get(&x, 2, &l, "node")?,
                        );
                        node_index.insert(tag, m.vertices.len() as u32);
                        m.vertices.push(p);
                    }
                }
            }
            "$Elements" => {
                let h: Vec<u64> = l.nums("$Elements")?;
                let blocks = get(&h, 0, &l, "$Elements")?;
                for _ in 0..blocks {
                    let b: Vec<u64> = l.nums("$Elements block")?;
                    let dim = get(&b, 0, &l, "$Elements block")? as u32;
                    let tag = get(&b, 1, &l, "$Elements block")? as u32;
                    let etype = get(&b, 2, &l, "$Elements block")?;
                    let n = get(&b, 3, &l, "$Elements block")?;
                    let phys = entity_phys.get(&(dim, tag)).cloned().unwrap_or_default();
                    for _ in 0..n {
                        let e: Vec<u64> = l.nums("element")?;
                        let node = |k: usize| -> Result<u32, MshError> {
                            let t = get(&e, k, &l, "element")?;
                            node_index
                                .get(&t)
                                .copied()
                                .ok_or_else(|| l.err(format!("element refers to unknown node {t}")))
                        };
                        match etype {
                            4 => {
                                m.tets.push([node(1)?, node(2)?, node(3)?, node(4)?]);
                                m.tet_tag.push(phys.first().copied().unwrap_or(0));
                            }
                            2 => {
                                m.faces.push([node(1)?, node(2)?, node(3)?]);
                                m.face_tags.push(phys.clone());
                            }
                            _ => {}
                        }
                    }
                }
                seen_elements = true;
            }
            _ => {}
        }
    }
    if !seen_format {
        return Err(MshError::Missing("MeshFormat"));
    }
    if !seen_elements {
        return Err(MshError::Missing("Elements"));
    }
    Ok(m)
}

/// Quality of a tetrahedral mesh.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Quality {
    pub nodes: usize,
    pub tets: usize,
    pub volume_cm3: f64,
    /// Radius ratio 3·r_in/r_circ (1 for a regular tet).
    pub min_radius_ratio: f64,
    pub mean_radius_ratio: f64,
    /// Tets with non-positive signed volume.
    pub inverted: usize,
    /// Tets with radius ratio below 0.1 (slivers).
    pub slivers: usize,
    /// Radius-ratio histogram: tets with ratio below each of
    /// [`HISTOGRAM_BOUNDS`] and at least the previous bound.
    pub histogram: Vec<(f64, usize)>,
    /// Slivers whose four corners all lie on the boundary: no interior
    /// node can move to mend them, so their cause is the surface
    /// triangulation (or a wall thin against its triangles).
    pub boundary_slivers: usize,
    /// Every tet's radius ratio (for counts below any floor; not written).
    #[serde(skip)]
    pub ratios: Vec<f64>,
}

/// Upper bounds of the radius-ratio histogram's bins.
pub const HISTOGRAM_BOUNDS: [f64; 8] = [0.001, 0.01, 0.1, 0.2, 0.3, 0.5, 0.7, 1.0 + 1e-12];

impl Quality {
    /// Tets with radius ratio below `floor`.
    pub fn below(&self, floor: f64) -> usize {
        self.ratios.iter().filter(|&&q| q < floor).count()
    }
}

pub fn signed_volume(p: &[Point3<f64>; 4]) -> f64 {
    (p[1] - p[0]).dot(&(p[2] - p[0]).cross(&(p[3] - p[0]))) / 6.0
}

/// 3·r_in / r_circ of a tetrahedron.
pub fn radius_ratio(p: &[Point3<f64>; 4]) -> f64 {
    let v = signed_volume(p).abs();
    let area = |a: usize, b: usize, c: usize| 0.5 * (p[b] - p[a]).cross(&(p[c] - p[a])).norm();
    let s = area(0, 1, 2) + area(0, 1, 3) + area(0, 2, 3) + area(1, 2, 3);
    if s == 0.0 || v == 0.0 {
        return 0.0;
    }
    let r_in = 3.0 * v / s;
    // circumradius: |a|² (b×c) + |b|² (c×a) + |c|² (a×b) over 12 V, edges from p0
    let (a, b, c) = (p[1] - p[0], p[2] - p[0], p[3] - p[0]);
    let num = b.cross(&c) * a.norm_squared()
        + c.cross(&a) * b.norm_squared()
        + a.cross(&b) * c.norm_squared();
    let r_circ = num.norm() / (12.0 * v);
    3.0 * r_in / r_circ
}

pub fn quality(m: &TetMesh) -> Quality {
    let mut vol = 0.0;
    let mut min_q = f64::INFINITY;
    let mut sum_q = 0.0;
    let mut inverted = 0;
    let mut slivers = 0;
    let mut boundary_slivers = 0;
    let mut ratios = Vec::with_capacity(m.tets.len());
    let mut histogram: Vec<(f64, usize)> = HISTOGRAM_BOUNDS.iter().map(|&b| (b, 0)).collect();
    let mut on_boundary = vec![false; m.vertices.len()];
    for f in &m.faces {
        for &v in f {
            if let Some(b) = on_boundary.get_mut(v as usize) {
                *b = true;
            }
        }
    }
    for t in &m.tets {
        let p = [
            m.vertices[t[0] as usize],
            m.vertices[t[1] as usize],
            m.vertices[t[2] as usize],
            m.vertices[t[3] as usize],
        ];
        let v = signed_volume(&p);
        if v <= 0.0 {
            inverted += 1;
        }
        vol += v;
        let q = radius_ratio(&p);
        slivers += (q < 0.1) as usize;
        if q < 0.1
            && t.iter()
                .all(|&v| on_boundary.get(v as usize) == Some(&true))
        {
            boundary_slivers += 1;
        }
        ratios.push(q);
        if let Some(bin) = histogram.iter_mut().find(|(b, _)| q < *b) {
            bin.1 += 1;
        }
        min_q = min_q.min(q);
        sum_q += q;
    }
    Quality {
        nodes: m.vertices.len(),
        tets: m.tets.len(),
        volume_cm3: vol,
        min_radius_ratio: if m.tets.is_empty() { 0.0 } else { min_q },
        mean_radius_ratio: sum_q / m.tets.len().max(1) as f64,
        inverted,
        slivers,
        histogram,
        boundary_slivers,
        ratios,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn regular_tet_has_ratio_one() {
        let p = [
            Point3::new(1.0, 1.0, 1.0),
            Point3::new(1.0, -1.0, -1.0),
            Point3::new(-1.0, 1.0, -1.0),
            Point3::new(-1.0, -1.0, 1.0),
        ];
        assert!((radius_ratio(&p) - 1.0).abs() < 1e-12);
        let flat = [
            p[0],
            p[1],
            p[2],
            Point3::from((p[0].coords + p[1].coords) * 0.5),
        ];
        assert_eq!(radius_ratio(&flat), 0.0);
    }

    #[test]
    fn histogram_counts_every_tet_once_and_finds_boundary_slivers() {
        let p = [
            Point3::new(1.0, 1.0, 1.0),
            Point3::new(1.0, -1.0, -1.0),
            Point3::new(-1.0, 1.0, -1.0),
            Point3::new(-1.0, -1.0, 1.0),
            // nearly in the plane of the first three: a sliver
            Point3::new(0.3, 0.3, -0.4 + 1e-4),
        ];
        let m = TetMesh {
            vertices: p.to_vec(),
            tets: vec![[0, 1, 2, 3], [0, 1, 2, 4]],
            tet_tag: vec![1, 1],
            // every node of the sliver is on the boundary, node 3 is not
            faces: vec![[0, 1, 2], [0, 1, 4], [1, 2, 4]],
            face_tags: vec![vec![2]; 3],
            physical: vec![],
        };
        let q = quality(&m);
        let total: usize = q.histogram.iter().map(|(_, n)| n).sum();
        assert_eq!(total, 2);
        assert_eq!(q.slivers, 1);
        assert_eq!(q.boundary_slivers, 1);
        assert_eq!(q.below(0.01), 1);
        assert_eq!(q.below(0.001), 1);
        assert_eq!(q.histogram.last().map(|b| b.1), Some(1)); // the regular tet
        assert!(q.min_radius_ratio < 1e-3);
    }

    #[test]
    fn a_written_mesh_reads_back_the_same() {
        let p = [
            Point3::new(0.0, 0.0, 0.0),
            Point3::new(1.0, 0.0, 0.0),
            Point3::new(0.0, 1.0, 0.0),
            Point3::new(0.0, 0.0, 1.0),
            Point3::new(1.0, 1.0, 1.0),
        ];
        let m = TetMesh {
            vertices: p.to_vec(),
            tets: vec![[0, 1, 2, 3], [1, 2, 3, 4]],
            tet_tag: vec![1, 1],
            faces: vec![[0, 2, 1], [0, 1, 3], [1, 4, 3], [0, 3, 2]],
            face_tags: vec![vec![2], vec![3, 5], vec![2], vec![3, 5]],
            physical: vec![
                (3, 1, "wall".into()),
                (2, 2, "lumen".into()),
                (2, 3, "serosa".into()),
                (2, 5, "group_patch".into()),
            ],
        };
        let mut text = Vec::new();
        m.write_msh(&mut text).unwrap();
        let back = parse(std::str::from_utf8(&text).unwrap()).unwrap();
        assert_eq!(back.vertices, m.vertices);
        assert_eq!(back.tets, m.tets);
        assert_eq!(back.tet_tag, m.tet_tag);
        // the names in gmsh's order (dimension, then tag)
        let mut names = m.physical.clone();
        names.rotate_left(1);
        assert_eq!(back.physical, names);
        // grouped by tag set, in order of first use
        assert_eq!(back.faces, vec![[0, 2, 1], [1, 4, 3], [0, 1, 3], [0, 3, 2]]);
        assert_eq!(
            back.face_tags,
            vec![vec![2], vec![2], vec![3, 5], vec![3, 5]]
        );
        assert_eq!(back.group_nodes("group_patch"), vec![0, 1, 2, 3]);
    }

    #[test]
    fn parses_a_minimal_file() {
        let text = "$MeshFormat\n4.1 0 8\n$EndMeshFormat\n$PhysicalNames\n2\n2 2 \"lumen\"\n3 1 \"wall\"\n$EndPhysicalNames\n$Entities\n0 0 1 1\n1 0 0 0 1 1 1 1 2 0\n1 0 0 0 1 1 1 1 1 1 1\n$EndEntities\n$Nodes\n1 4 1 4\n3 1 0 4\n1\n2\n3\n4\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n$EndNodes\n$Elements\n2 2 1 2\n2 1 2 1\n1 1 3 2\n3 1 4 1\n2 1 2 3 4\n$EndElements\n";
        let m = parse(text).unwrap();
        assert_eq!(m.vertices.len(), 4);
        assert_eq!(m.tets, vec![[0, 1, 2, 3]]);
        assert_eq!(m.tet_tag, vec![1]);
        assert_eq!(m.faces, vec![[0, 2, 1]]);
        assert_eq!(m.face_tags, vec![vec![2]]);
        assert_eq!(m.physical.len(), 2);
        let q = quality(&m);
        assert_eq!(q.inverted, 0);
        assert!((q.volume_cm3 - 1.0 / 6.0).abs() < 1e-12);
        assert!(matches!(
            parse("$MeshFormat\n2.2 0 8\n$EndMeshFormat\n"),
            Err(MshError::Version(_))
        ));
    }
}
