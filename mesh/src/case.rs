//! bundle: the case mesh as other tools read it (SPEC §3) — gmsh 4.1
//! `.msh` with physical groups, VTK XML `.vtu` with every field and of the
//! tagged boundary triangles, XDMF (in `crate::xdmf`) for dolfinx and
//! meshio, and legacy DOLFIN XML with mesh value collections for the
//! boundary and region tags.
//!
//! One cell order and one node order hold in every file: nodes as in the
//! wall mesh, cells grouped by region (stable within a region), boundary
//! faces grouped by their set of surface groups. `mesh.msh` numbers nodes
//! 1..n, tetrahedra 1..t and boundary triangles t+1..t+f in that order.

use crate::msh::TetMesh;
use nalgebra::Point3;
use std::io::{self, Write};

/// Where a field lives.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Location {
    Point,
    Cell,
}

/// A named field: `count × components` values, components interleaved.
#[derive(Debug, Clone, PartialEq)]
pub struct Field {
    pub name: String,
    pub location: Location,
    pub components: usize,
    pub data: Vec<f64>,
}

/// A physical group of the case mesh.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Group {
    pub name: String,
    pub dim: u32,
    pub id: u32,
    /// Elements in it (tetrahedra or boundary triangles).
    pub elements: usize,
    /// The wall surfaces (lumen, serosa, inlet, outlet) its faces lie on;
    /// for volumes, `wall`.
    pub covers: Vec<String>,
}

/// The mesh of a case with its groups and fields, in bundle order.
///
/// The physical groups partition the mesh: every tetrahedron is in exactly
/// one volume group and every boundary triangle in exactly one surface
/// group (readers such as dolfinx's gmshio and meshio's `gmsh:physical`
/// take one group per element). A face goes to the most specific group
/// that holds it: `contact_1`/`contact_2`, then a painted `group_<name>`,
/// then its wall surface; `face_base` keeps each face's wall surface.
#[derive(Debug, Clone, PartialEq)]
pub struct CaseMesh {
    pub vertices: Vec<Point3<f64>>,
    pub tets: Vec<[u32; 4]>,
    pub tet_groups: Vec<Vec<u32>>,
    pub faces: Vec<[u32; 3]>,
    pub face_groups: Vec<Vec<u32>>,
    /// Each face's wall surface id (lumen, serosa, inlet or outlet; 0: none).
    pub face_base: Vec<u32>,
    pub groups: Vec<Group>,
    pub fields: Vec<Field>,
}

/// Physical volume ids: the healthy `wall` is 1, the other regions
/// 100 + region id.
pub const WALL_ID: u32 = 1;
pub const REGION_ID0: u32 = 100;
/// The wall's own surfaces, in this order.
pub const WALL_SURFACES: [&str; 4] = ["lumen", "serosa", "inlet", "outlet"];

impl CaseMesh {
    /// Assemble from the wall mesh, each cell's region id with the region
    /// names (id 0, healthy, is the group `wall`), extra surface groups
    /// given as face-index lists into `m.faces` (they take their faces from
    /// the groups below them), and fields in `m`'s order. Empty groups are
    /// left out.
    pub fn assemble(
        m: &TetMesh,
        region: &[u32],
        region_names: &[&str],
        extra_surfaces: &[(&str, &[usize])],
        fields: Vec<Field>,
    ) -> CaseMesh {
        let nt = m.tets.len();
        let region_of = |c: usize| region.get(c).copied().unwrap_or(0);
        let volume_id = |r: u32| if r == 0 { WALL_ID } else { REGION_ID0 + r };
        // cells grouped by region, stable
        let mut cell_order: Vec<usize> = (0..nt).collect();
        cell_order.sort_by_key(|&c| region_of(c));
        let mut groups = Vec::new();
        for (id, name) in region_names.iter().enumerate() {
            let n = region.iter().filter(|&&r| r as usize == id).count();
            if n > 0 {
                groups.push(Group {
                    name: if id == 0 {
                        "wall".into()
                    } else {
                        (*name).into()
                    },
                    dim: 3,
                    id: volume_id(id as u32),
                    elements: n,
                    covers: vec!["wall".into()],
                });
            }
        }
        let tet_groups = cell_order
            .iter()
            .map(|&c| vec![volume_id(region_of(c))])
            .collect();
        // surfaces: wall surfaces < painted groups < extra groups
        let surf: Vec<(String, u32)> = m
            .physical
            .iter()
            .filter(|p| p.0 == 2)
            .map(|p| (p.2.clone(), p.1))
            .collect();
        let base_ids: Vec<u32> = WALL_SURFACES
            .iter()
            .filter_map(|w| surf.iter().find(|(n, _)| n == w).map(|x| x.1))
            .collect();
        let nf = m.faces.len();
        let tags = |f: usize| m.face_tags.get(f).map(|t| t.as_slice()).unwrap_or(&[]);
        let face_base: Vec<u32> = (0..nf)
            .map(|f| {
                tags(f)
                    .iter()
                    .copied()
                    .find(|t| base_ids.contains(t))
                    .unwrap_or(0)
            })
            .collect();
        let mut face_id: Vec<u32> = (0..nf)
            .map(|f| {
                tags(f)
                    .iter()
                    .copied()
                    .find(|t| !base_ids.contains(t))
                    .unwrap_or(face_base[f])
            })
            .collect();
        let mut names = surf.clone();
        let mut next = surf.iter().map(|p| p.1).max().unwrap_or(0).max(10) + 1;
        for (name, faces) in extra_surfaces {
            if faces.is_empty() {
                continue;
            }
            for &f in *faces {
                if let Some(x) = face_id.get_mut(f) {
                    *x = next;
                }
            }
            names.push(((*name).into(), next));
            next += 1;
        }
        let id_name = |id: u32| names.iter().find(|x| x.1 == id).map(|x| x.0.clone());
        for (name, id) in &names {
            let members: Vec<usize> = (0..nf).filter(|&f| face_id[f] == *id).collect();
            if members.is_empty() {
                continue;
            }
            let mut covers: Vec<String> = members
                .iter()
                .filter_map(|&f| id_name(face_base[f]))
                .collect();
            covers.sort_by_key(|c| WALL_SURFACES.iter().position(|w| w == c));
            covers.dedup();
            groups.push(Group {
                name: name.clone(),
                dim: 2,
                id: *id,
                elements: members.len(),
                covers,
            });
        }
        // group order in the file: wall surfaces first, as `names`
        let mut face_order: Vec<usize> = (0..nf).collect();
        let rank = |id: u32| names.iter().position(|x| x.1 == id).unwrap_or(usize::MAX);
        face_order.sort_by_key(|&f| rank(face_id[f]));
        let fields = fields
            .into_iter()
            .map(|mut f| {
                if f.location == Location::Cell {
                    let k = f.components;
                    f.data = cell_order
                        .iter()
                        .flat_map(|&c| f.data[k * c..k * c + k].iter().copied())
                        .collect();
                }
                f
            })
            .collect();
        CaseMesh {
            vertices: m.vertices.clone(),
            tets: cell_order.iter().map(|&c| m.tets[c]).collect(),
            tet_groups,
            faces: face_order.iter().map(|&f| m.faces[f]).collect(),
            face_groups: face_order.iter().map(|&f| vec![face_id[f]]).collect(),
            face_base: face_order.iter().map(|&f| face_base[f]).collect(),
            groups,
            fields,
        }
    }

    pub fn group(&self, name: &str) -> Option<&Group> {
        self.groups.iter().find(|g| g.name == name)
    }

    pub fn field(&self, name: &str) -> Option<&Field> {
        self.fields.iter().find(|f| f.name == name)
    }

    /// Runs of identical group sets: (first element, end, set).
    fn runs(sets: &[Vec<u32>]) -> Vec<(usize, usize, &Vec<u32>)> {
        let mut out: Vec<(usize, usize, &Vec<u32>)> = Vec::new();
        for (i, s) in sets.iter().enumerate() {
            match out.last_mut() {
                Some(r) if r.2 == s => r.1 = i + 1,
                _ => out.push((i, i + 1, s)),
            }
        }
        out
    }

    fn bbox(&self, nodes: impl Iterator<Item = u32>) -> [f64; 6] {
        let mut b = [
            f64::INFINITY,
            f64::INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NEG_INFINITY,
            f64::NEG_INFINITY,
        ];
        for v in nodes {
            let p = self.vertices[v as usize];
            for k in 0..3 {
                b[k] = b[k].min(p[k]);
                b[k + 3] = b[k + 3].max(p[k]);
            }
        }
        b
    }

    /// gmsh 4.1 ASCII: one discrete entity per run of elements with the
    /// same physical groups; all nodes in one block on the first volume.
    pub fn write_msh(&self, mut w: impl Write) -> io::Result<()> {
        writeln!(w, "$MeshFormat\n4.1 0 8\n$EndMeshFormat")?;
        writeln!(w, "$PhysicalNames\n{}", self.groups.len())?;
        for g in &self.groups {
            writeln!(w, "{} {} \"{}\"", g.dim, g.id, g.name)?;
        }
        writeln!(w, "$EndPhysicalNames")?;
        let vol = Self::runs(&self.tet_groups);
        let sur = Self::runs(&self.face_groups);
        writeln!(w, "$Entities\n0 0 {} {}", sur.len(), vol.len())?;
        let fmt_set = |s: &Vec<u32>| {
            let mut t = format!("{}", s.len());
            for x in s {
                t.push_str(&format!(" {x}"));
            }
            t
        };
        let fmt_box =
            |b: [f64; 6]| format!("{} {} {} {} {} {}", b[0], b[1], b[2], b[3], b[4], b[5]);
        for (k, (a, b, set)) in sur.iter().enumerate() {
            let bb = self.bbox(self.faces[*a..*b].iter().flatten().copied());
            writeln!(w, "{} {} {} 0", k + 1, fmt_box(bb), fmt_set(set))?;
        }
        let bounding: String = (1..=sur.len()).map(|s| format!(" {s}")).collect();
        for (k, (a, b, set)) in vol.iter().enumerate() {
            let bb = self.bbox(self.tets[*a..*b].iter().flatten().copied());
            writeln!(
                w,
                "{} {} {} {}{bounding}",
                k + 1,
                fmt_box(bb),
                fmt_set(set),
                sur.len()
            )?;
        }
        writeln!(w, "$EndEntities")?;
        crate::msh::write_nodes_and_elements_header(
            &mut w,
            &self.vertices,
            vol.len() + sur.len(),
            self.tets.len() + self.faces.len(),
        )?;
        let nt = self.tets.len();
        for (k, (a, b, _)) in vol.iter().enumerate() {
            writeln!(w, "3 {} 4 {}", k + 1, b - a)?;
            for (i, t) in self.tets[*a..*b].iter().enumerate() {
                writeln!(
                    w,
                    "{} {} {} {} {}",
                    a + i + 1,
                    t[0] + 1,
                    t[1] + 1,
                    t[2] + 1,
                    t[3] + 1
                )?;
            }
        }
        for (k, (a, b, _)) in sur.iter().enumerate() {
            writeln!(w, "2 {} 2 {}", k + 1, b - a)?;
            for (i, f) in self.faces[*a..*b].iter().enumerate() {
                writeln!(
                    w,
                    "{} {} {} {}",
                    nt + a + i + 1,
                    f[0] + 1,
                    f[1] + 1,
                    f[2] + 1
                )?;
            }
        }
        writeln!(w, "$EndElements")
    }

    /// VTK XML unstructured grid, every field as point or cell data.
    pub fn write_vtu(&self, w: impl Write) -> Result<(), vtkio::Error> {
        use vtkio::model::*;
        let nt = self.tets.len() as u64;
        let attr = |f: &Field| {
            if crate::xdmf::INTEGER_FIELDS.contains(&f.name.as_str()) {
                Attribute::scalars(f.name.as_str(), f.components as u32).with_data(
                    f.data
                        .iter()
                        .map(|&x| x.round() as i32)
                        .collect::<Vec<i32>>(),
                )
            } else if f.components == 1 {
                Attribute::scalars(f.name.as_str(), 1).with_data(f.data.clone())
            } else {
                Attribute::DataArray(DataArray {
                    name: f.name.clone(),
                    elem: if f.components == 3 {
                        ElementType::Vectors
                    } else {
                        ElementType::Generic(f.components as u32)
                    },
                    data: IOBuffer::F64(f.data.clone()),
                })
            }
        };
        let vtk = Vtk {
            version: Version::new((1, 0)),
            title: "case mesh written by pipeline (units: cm, s, kPa)".into(),
            byte_order: ByteOrder::LittleEndian,
            file_path: None,
            data: DataSet::inline(UnstructuredGridPiece {
                points: IOBuffer::F64(self.vertices.iter().flat_map(|p| [p.x, p.y, p.z]).collect()),
                cells: Cells {
                    cell_verts: VertexNumbers::XML {
                        connectivity: self.tets.iter().flatten().map(|&v| v as u64).collect(),
                        offsets: (1..=nt).map(|k| 4 * k).collect(),
                    },
                    types: vec![CellType::Tetra; self.tets.len()],
                },
                data: Attributes {
                    point: self
                        .fields
                        .iter()
                        .filter(|f| f.location == Location::Point)
                        .map(attr)
                        .collect(),
                    cell: self
                        .fields
                        .iter()
                        .filter(|f| f.location == Location::Cell)
                        .map(attr)
                        .collect(),
                },
            }),
        };
        vtk.write_xml(w)
    }

    /// VTK XML unstructured grid of boundary triangles, with Int32 cell
    /// data `boundary` (each face's wall surface id) and `group` (its
    /// physical group id). All faces over all the mesh's nodes (point *i* is
    /// node *i*), or the faces `subset` over only the nodes they use, with
    /// the Int64 point data `node` giving each point's node index.
    pub fn write_boundary_vtu(
        &self,
        subset: Option<&[usize]>,
        w: impl Write,
    ) -> Result<(), vtkio::Error> {
        use vtkio::model::*;
        let all: Vec<usize>;
        let faces = match subset {
            Some(s) => s,
            None => {
                all = (0..self.faces.len()).collect();
                &all
            }
        };
        let (base, own) = (self.boundary_tags(), self.group_tags());
        let mut point_of = vec![u32::MAX; self.vertices.len()];
        let mut nodes: Vec<u32> = Vec::new();
        if subset.is_none() {
            nodes = (0..self.vertices.len() as u32).collect();
            point_of = nodes.clone();
        } else {
            for &f in faces {
                for &v in &self.faces[f] {
                    if point_of[v as usize] == u32::MAX {
                        point_of[v as usize] = nodes.len() as u32;
                        nodes.push(v);
                    }
                }
            }
        }
        let nf = faces.len() as u64;
        let mut point = Vec::new();
        if subset.is_some() {
            point.push(
                Attribute::scalars("node", 1)
                    .with_data(nodes.iter().map(|&v| v as i64).collect::<Vec<i64>>()),
            );
        }
        let tag = |name: &str, t: &[u32]| {
            Attribute::scalars(name, 1)
                .with_data(faces.iter().map(|&f| t[f] as i32).collect::<Vec<i32>>())
        };
        let vtk = Vtk {
            version: Version::new((1, 0)),
            title: "boundary triangles written by pipeline (units: cm)".into(),
            byte_order: ByteOrder::LittleEndian,
            file_path: None,
            data: DataSet::inline(UnstructuredGridPiece {
                points: IOBuffer::F64(
                    nodes
                        .iter()
                        .flat_map(|&v| {
                            let p = self.vertices[v as usize];
                            [p.x, p.y, p.z]
                        })
                        .collect(),
                ),
                cells: Cells {
                    cell_verts: VertexNumbers::XML {
                        connectivity: faces
                            .iter()
                            .flat_map(|&f| self.faces[f].map(|v| point_of[v as usize] as u64))
                            .collect(),
                        offsets: (1..=nf).map(|k| 3 * k).collect(),
                    },
                    types: vec![CellType::Triangle; faces.len()],
                },
                data: Attributes {
                    point,
                    cell: vec![tag("boundary", &base), tag("group", &own)],
                },
            }),
        };
        vtk.write_xml(w)
    }

    /// The surface groups with faces, each with its faces' indices, in
    /// group order: the blocks of `boundary.vtm`.
    pub fn surface_blocks(&self) -> Vec<(&Group, Vec<usize>)> {
        let own = self.group_tags();
        self.groups
            .iter()
            .filter(|g| g.dim == 2)
            .map(|g| (g, (0..own.len()).filter(|&f| own[f] == g.id).collect()))
            .filter(|(_, f): &(&Group, Vec<usize>)| !f.is_empty())
            .collect()
    }

    /// A VTK multiblock file naming one block per surface group, the block
    /// of group *g* being the file `<dir>/<g>.vtu` (written with
    /// [`CaseMesh::write_boundary_vtu`] over the group's faces).
    pub fn write_boundary_vtm(&self, dir: &str, mut w: impl Write) -> io::Result<()> {
        writeln!(
            w,
            "<?xml version=\"1.0\"?>\n<VTKFile type=\"vtkMultiBlockDataSet\" version=\"1.0\" byte_order=\"LittleEndian\">\n  <vtkMultiBlockDataSet>"
        )?;
        for (k, (g, _)) in self.surface_blocks().iter().enumerate() {
            writeln!(
                w,
                "    <DataSet index=\"{k}\" name=\"{}\" file=\"{dir}/{}.vtu\"/>",
                g.name, g.name
            )?;
        }
        writeln!(w, "  </vtkMultiBlockDataSet>\n</VTKFile>")
    }

    /// Each face's wall surface tag (lumen, serosa, inlet or outlet; 0 if none).
    pub fn boundary_tags(&self) -> Vec<u32> {
        self.face_base.clone()
    }

    /// Each face's own (most specific) group id.
    pub fn group_tags(&self) -> Vec<u32> {
        self.face_groups
            .iter()
            .map(|g| g.first().copied().unwrap_or(0))
            .collect()
    }

    /// Faces on wall surface `name` (whatever group they are in).
    pub fn faces_on(&self, name: &str) -> Vec<usize> {
        let Some(id) = self.group(name).map(|g| g.id) else {
            return vec![];
        };
        (0..self.faces.len())
            .filter(|&f| self.face_base[f] == id)
            .collect()
    }

    /// Surface groups other than the four wall surfaces.
    pub fn extra_surface_groups(&self) -> Vec<&Group> {
        self.groups
            .iter()
            .filter(|g| g.dim == 2 && !WALL_SURFACES.contains(&g.name.as_str()))
            .collect()
    }

    /// Legacy DOLFIN XML mesh. Each tetrahedron is written with its
    /// vertices in ascending order, as DOLFIN orders them anyway, so that a
    /// facet's local index (the vertex opposite it) means the same to us
    /// and to DOLFIN.
    pub fn write_dolfin_mesh(&self, mut w: impl Write) -> io::Result<()> {
        writeln!(
            w,
            "<?xml version=\"1.0\"?>\n<dolfin xmlns:dolfin=\"http://fenicsproject.org\">\n  <mesh celltype=\"tetrahedron\" dim=\"3\">"
        )?;
        writeln!(w, "    <vertices size=\"{}\">", self.vertices.len())?;
        for (i, p) in self.vertices.iter().enumerate() {
            writeln!(
                w,
                "      <vertex index=\"{i}\" x=\"{}\" y=\"{}\" z=\"{}\" />",
                p.x, p.y, p.z
            )?;
        }
        writeln!(
            w,
            "    </vertices>\n    <cells size=\"{}\">",
            self.tets.len()
        )?;
        for (i, t) in self.tets.iter().enumerate() {
            let mut s = *t;
            s.sort_unstable();
            writeln!(
                w,
                "      <tetrahedron index=\"{i}\" v0=\"{}\" v1=\"{}\" v2=\"{}\" v3=\"{}\" />",
                s[0], s[1], s[2], s[3]
            )?;
        }
        writeln!(w, "    </cells>\n  </mesh>\n</dolfin>")
    }

    /// A DOLFIN mesh value collection of dimension 3 (each cell's `value`)
    /// or 2 (boundary faces: `(cell, local facet, value)`).
    pub fn write_dolfin_mvc(
        &self,
        name: &str,
        dim: u32,
        values: &[(usize, usize, u32)],
        mut w: impl Write,
    ) -> io::Result<()> {
        writeln!(
            w,
            "<?xml version=\"1.0\"?>\n<dolfin xmlns:dolfin=\"http://fenicsproject.org\">"
        )?;
        writeln!(
            w,
            "  <mesh_value_collection name=\"{name}\" type=\"uint\" dim=\"{dim}\" size=\"{}\">",
            values.len()
        )?;
        for (c, e, v) in values {
            writeln!(
                w,
                "    <value cell_index=\"{c}\" local_entity=\"{e}\" value=\"{v}\" />"
            )?;
        }
        writeln!(w, "  </mesh_value_collection>\n</dolfin>")
    }

    /// (cell, local facet in DOLFIN's sorted order) of every boundary face.
    pub fn face_cells_dolfin(&self) -> Vec<Option<(usize, usize)>> {
        let tm = TetMesh {
            vertices: vec![],
            tets: self.tets.clone(),
            tet_tag: vec![],
            faces: self.faces.clone(),
            face_tags: vec![],
            physical: vec![],
        };
        tm.boundary_face_cells()
            .iter()
            .zip(&self.faces)
            .map(|(c, f)| {
                let c = (*c)? as usize;
                let mut s = self.tets[c];
                s.sort_unstable();
                let local = s.iter().position(|v| !f.contains(v))?;
                Some((c, local))
            })
            .collect()
    }
}

/// Why a bundle's case mesh cannot be read back: the file and what is
/// wrong with it.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{file}: {why}")]
pub struct ReadError {
    pub file: &'static str,
    pub why: String,
}

impl CaseMesh {
    /// The case mesh from the bytes of a bundle's `mesh.msh` (nodes, cells,
    /// boundary faces and their groups), `mesh.vtu` (the fields) and
    /// `boundary.vtu` (each boundary face's wall surface), with the group
    /// table of its manifest.
    pub fn from_bundle_files(
        msh: &[u8],
        vtu: &[u8],
        boundary_vtu: &[u8],
        groups: Vec<Group>,
    ) -> Result<CaseMesh, ReadError> {
        use vtkio::model::{DataSet, Piece};
        let bad = |file: &'static str, why: String| ReadError { file, why };
        let text = std::str::from_utf8(msh).map_err(|e| bad("mesh.msh", e.to_string()))?;
        let m = crate::msh::parse(text).map_err(|e| bad("mesh.msh", e.to_string()))?;
        let vtk = vtkio::Vtk::parse_xml(vtu)
            .map_err(|e| bad("mesh.vtu", format!("cannot be read: {e}")))?;
        let DataSet::UnstructuredGrid { pieces, .. } = vtk.data else {
            return Err(bad("mesh.vtu", "not an unstructured grid".into()));
        };
        let Some(Piece::Inline(piece)) = pieces.into_iter().next() else {
            return Err(bad("mesh.vtu", "no inline piece".into()));
        };
        let bvtk = vtkio::Vtk::parse_xml(boundary_vtu)
            .map_err(|e| bad("boundary.vtu", format!("cannot be read: {e}")))?;
        let face_base = match bvtk.data {
            DataSet::UnstructuredGrid { pieces, .. } => match pieces.into_iter().next() {
                Some(Piece::Inline(p)) => p
                    .data
                    .cell
                    .iter()
                    .filter_map(vtu_array)
                    .find(|(name, k, _)| name == "boundary" && *k == 1)
                    .map(|(_, _, v)| v.iter().map(|&x| x as u32).collect::<Vec<u32>>()),
                _ => None,
            },
            _ => None,
        }
        .filter(|v| v.len() == m.faces.len())
        .ok_or_else(|| {
            bad(
                "boundary.vtu",
                "no `boundary` cell array with one tag per boundary triangle of mesh.msh".into(),
            )
        })?;
        let mut fields = Vec::new();
        for (arrays, location) in [
            (&piece.data.point, Location::Point),
            (&piece.data.cell, Location::Cell),
        ] {
            for (name, components, data) in arrays.iter().filter_map(vtu_array) {
                fields.push(Field {
                    name,
                    location,
                    components,
                    data,
                });
            }
        }
        for f in &fields {
            let count = if f.location == Location::Point {
                m.vertices.len()
            } else {
                m.tets.len()
            };
            if f.data.len() != count * f.components {
                return Err(bad(
                    "mesh.vtu",
                    format!(
                        "field `{}` has {} values, not {count} × {} (run `pipeline check`)",
                        f.name,
                        f.data.len(),
                        f.components
                    ),
                ));
            }
        }
        Ok(CaseMesh {
            vertices: m.vertices,
            tet_groups: vec![vec![]; m.tets.len()],
            tets: m.tets,
            faces: m.faces,
            face_groups: m.face_tags,
            groups,
            face_base,
            fields,
        })
    }
}

/// A VTU data array's name, components and values (as f64).
pub fn vtu_array(a: &vtkio::model::Attribute) -> Option<(String, usize, Vec<f64>)> {
    use vtkio::model::{Attribute, IOBuffer};
    match a {
        Attribute::DataArray(d) => {
            let v: Vec<f64> = match &d.data {
                IOBuffer::F64(v) => v.clone(),
                IOBuffer::F32(v) => v.iter().map(|&x| x as f64).collect(),
                IOBuffer::I32(v) => v.iter().map(|&x| x as f64).collect(),
                IOBuffer::I64(v) => v.iter().map(|&x| x as f64).collect(),
                IOBuffer::U8(v) => v.iter().map(|&x| x as f64).collect(),
                IOBuffer::U32(v) => v.iter().map(|&x| x as f64).collect(),
                _ => return None,
            };
            Some((d.name.clone(), d.elem.num_comp() as usize, v))
        }
        Attribute::Field { .. } => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::samples::{swept_annulus_tets, Centreline};

    fn case() -> CaseMesh {
        let m = swept_annulus_tets(&Centreline::Straight { length: 4.0 }, 1.0, 1.3, 1, 12, 8);
        // region 2 on the second half
        let region: Vec<u32> = m
            .tets
            .iter()
            .map(|t| u32::from(t.iter().map(|&v| m.vertices[v as usize].x).sum::<f64>() > 8.0))
            .map(|b| 2 * b)
            .collect();
        let cell_id: Vec<f64> = (0..m.tets.len()).map(|c| c as f64).collect();
        let x: Vec<f64> = m.vertices.iter().map(|p| p.x).collect();
        let serosa = m.surface_tag("serosa").unwrap();
        let contact: Vec<usize> = (0..m.faces.len())
            .filter(|&f| m.face_tags[f].contains(&serosa))
            .take(5)
            .collect();
        CaseMesh::assemble(
            &m,
            &region,
            &["healthy", "patch", "strangulation"],
            &[("contact_1", &contact), ("contact_2", &[])],
            vec![
                Field {
                    name: "x".into(),
                    location: Location::Point,
                    components: 1,
                    data: x,
                },
                Field {
                    name: "cell_id".into(),
                    location: Location::Cell,
                    components: 1,
                    data: cell_id,
                },
                Field {
                    name: "region".into(),
                    location: Location::Cell,
                    components: 1,
                    data: region.iter().map(|&r| r as f64).collect(),
                },
            ],
        )
    }

    /// What the bundle writes, read back: the same mesh, groups, faces'
    /// wall surfaces and fields (tet_groups aside, which the files do not
    /// carry); missing facet tags are refused with the file named.
    #[test]
    fn the_bundle_files_read_back_as_the_case_mesh() {
        let c = case();
        let (mut msh, mut vtu, mut xdmf) = (Vec::new(), Vec::new(), Vec::new());
        c.write_msh(&mut msh).unwrap();
        c.write_vtu(&mut vtu).unwrap();
        c.write_boundary_vtu(None, &mut xdmf).unwrap();
        let back = CaseMesh::from_bundle_files(&msh, &vtu, &xdmf, c.groups.clone()).unwrap();
        assert_eq!(back.vertices.len(), c.vertices.len());
        for (a, b) in back.vertices.iter().zip(&c.vertices) {
            assert!((a - b).norm() < 1e-12 * (1.0 + b.coords.norm()));
        }
        assert_eq!(back.tets, c.tets);
        assert_eq!(back.faces, c.faces);
        assert_eq!(back.face_groups, c.face_groups);
        assert_eq!(back.face_base, c.face_base);
        assert_eq!(back.groups, c.groups);
        for f in &c.fields {
            let g = back.field(&f.name).unwrap();
            assert_eq!((g.location, g.components), (f.location, f.components));
            assert_eq!(g.data, f.data, "{}", f.name);
        }
        // no facet tags: refused, naming the file
        assert!(
            CaseMesh::from_bundle_files(&msh, &vtu, b"", c.groups.clone())
                .is_err_and(|e| e.file == "boundary.vtu")
        );
    }

    /// The multiblock's blocks are the surface groups, they hold every
    /// boundary face once, and a block's points map back to the mesh's
    /// nodes through `node`.
    #[test]
    fn boundary_blocks_partition_the_faces_and_name_their_nodes() {
        use vtkio::model::{DataSet, Piece};
        let c = case();
        let blocks = c.surface_blocks();
        let mut seen = vec![0; c.faces.len()];
        for (g, faces) in &blocks {
            assert_eq!(faces.len(), g.elements, "{}", g.name);
            for &f in faces {
                seen[f] += 1;
            }
        }
        assert!(seen.iter().all(|&k| k == 1));
        let mut vtm = Vec::new();
        c.write_boundary_vtm("boundary", &mut vtm).unwrap();
        let vtm = String::from_utf8(vtm).unwrap();
        for (g, _) in &blocks {
            assert!(vtm.contains(&format!("name=\"{0}\" file=\"boundary/{0}.vtu\"", g.name)));
        }
        let (g, faces) = &blocks[1];
        let mut out = Vec::new();
        c.write_boundary_vtu(Some(faces), &mut out).unwrap();
        let DataSet::UnstructuredGrid { pieces, .. } =
            vtkio::Vtk::parse_xml(&out[..]).unwrap().data
        else {
            panic!()
        };
        let Some(Piece::Inline(p)) = pieces.into_iter().next() else {
            panic!()
        };
        let node = p
            .data
            .point
            .iter()
            .filter_map(vtu_array)
            .find(|a| a.0 == "node")
            .unwrap()
            .2;
        let group = p
            .data
            .cell
            .iter()
            .filter_map(vtu_array)
            .find(|a| a.0 == "group")
            .unwrap()
            .2;
        assert!(group.iter().all(|&x| x as u32 == g.id));
        let pts = p.points.into_vec::<f64>().unwrap();
        for (k, &v) in node.iter().enumerate() {
            let q = c.vertices[v as usize];
            assert_eq!(
                [pts[3 * k], pts[3 * k + 1], pts[3 * k + 2]],
                [q.x, q.y, q.z]
            );
        }
    }

    #[test]
    fn msh_round_trip_keeps_cells_faces_and_every_group() {
        let c = case();
        let names: Vec<&str> = c.groups.iter().map(|g| g.name.as_str()).collect();
        assert_eq!(
            names,
            [
                "wall",
                "strangulation",
                "lumen",
                "serosa",
                "inlet",
                "outlet",
                "contact_1"
            ]
        );
        // a partition: every element in exactly one group of its dimension
        let total = |d: u32| {
            c.groups
                .iter()
                .filter(|g| g.dim == d)
                .map(|g| g.elements)
                .sum::<usize>()
        };
        assert_eq!(total(3), c.tets.len());
        assert_eq!(total(2), c.faces.len());
        assert_eq!(c.group("contact_1").unwrap().covers, ["serosa"]);
        assert_eq!(
            c.faces_on("serosa").len(),
            c.group("serosa").unwrap().elements + 5
        );
        assert_eq!(c.group("contact_1").unwrap().elements, 5);
        let mut buf = Vec::new();
        c.write_msh(&mut buf).unwrap();
        let back = crate::msh::parse(std::str::from_utf8(&buf).unwrap()).unwrap();
        assert_eq!(back.vertices, c.vertices);
        assert_eq!(back.tets, c.tets);
        assert_eq!(back.faces, c.faces);
        for g in &c.groups {
            assert!(back.physical.contains(&(g.dim, g.id, g.name.clone())));
            if g.dim == 2 {
                let n = back.face_tags.iter().filter(|t| t.contains(&g.id)).count();
                assert_eq!(n, g.elements, "{}", g.name);
            }
        }
        // one group per element
        assert!(back.face_tags.iter().all(|t| t.len() == 1));
        assert!(back
            .tet_tag
            .iter()
            .all(|&t| t == WALL_ID || t == REGION_ID0 + 2));
        // cells grouped by region, cell fields permuted with them
        let cell_id = &c.field("cell_id").unwrap().data;
        let mut seen = cell_id.clone();
        seen.sort_by(f64::total_cmp);
        assert!(seen.iter().enumerate().all(|(i, &x)| x == i as f64));
        let first_strang = c
            .tet_groups
            .iter()
            .position(|g| g[0] == REGION_ID0 + 2)
            .unwrap();
        assert!(c.tet_groups[first_strang..]
            .iter()
            .all(|g| g[0] == REGION_ID0 + 2));
    }

    #[test]
    fn dolfin_local_facets_are_opposite_the_missing_vertex() {
        let c = case();
        let fc = c.face_cells_dolfin();
        assert!(fc.iter().all(|x| x.is_some()));
        for (f, x) in c.faces.iter().zip(&fc) {
            let (cell, local) = x.unwrap();
            let mut s = c.tets[cell];
            s.sort_unstable();
            let mut rest: Vec<u32> = (0..4).filter(|&k| k != local).map(|k| s[k]).collect();
            let mut ff = f.to_vec();
            rest.sort_unstable();
            ff.sort_unstable();
            assert_eq!(rest, ff);
        }
    }
}
