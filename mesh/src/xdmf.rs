//! XDMF 3 of the case mesh, its heavy data (the arrays) either inline as
//! XML or in an HDF5 file beside the XDMF files.
//!
//! Three files describe one mesh:
//! - `<name>.xdmf`: grid `mesh`, the tetrahedra with every field (`region`
//!   first, so that dolfinx's `read_meshtags(mesh, "mesh")` gives it);
//! - `<name>_facets.xdmf`: grid `facets`, the boundary triangles with the
//!   tags `boundary` (wall surface) and `groups` (physical group). One grid,
//!   so that meshio, which reads one grid per file, takes it;
//! - `<name>_tags.xdmf`: one grid per tag (`regions`, `boundary`, `groups`),
//!   each with that tag as its only attribute, so that dolfinx's
//!   `read_meshtags(mesh, name)` finds each by name.
//!
//! This crate writes no HDF5 itself: in HDF5 mode the writers name each
//! array `<file>:/<path>` and hand it to [`Heavy`], from which the caller
//! writes the `.h5` file. Arrays shared by several grids or files (the
//! points, the triangles) are stored once.

use crate::case::{CaseMesh, Field, Location};
use std::io::{self, Write};

/// The values of one heavy-data array, row-major.
#[derive(Debug, Clone, PartialEq)]
pub enum Values {
    F64(Vec<f64>),
    I64(Vec<i64>),
    I32(Vec<i32>),
}

/// One array of an HDF5 file: its path inside the file, shape and values.
#[derive(Debug, Clone, PartialEq)]
pub struct Dataset {
    pub path: String,
    pub shape: Vec<usize>,
    pub values: Values,
}

/// Where the data items of XDMF files go: inline XML, or the datasets of
/// the HDF5 file `h5` (a name relative to the XDMF files).
#[derive(Debug, Clone, Default)]
pub struct Heavy {
    h5: Option<String>,
    datasets: Vec<Dataset>,
}

/// Fields stored as integers (VTK Int32, XDMF Int), whatever their f64 data.
pub const INTEGER_FIELDS: &[&str] = &["region"];

fn integer(f: &Field) -> bool {
    INTEGER_FIELDS.contains(&f.name.as_str())
}

impl Heavy {
    /// Every array written into the XDMF files as XML text.
    pub fn inline() -> Heavy {
        Heavy::default()
    }

    /// Every array in the HDF5 file `file`, which the caller writes from
    /// [`Heavy::datasets`] once the XDMF files are written.
    pub fn hdf5(file: &str) -> Heavy {
        Heavy {
            h5: Some(file.to_string()),
            datasets: Vec::new(),
        }
    }

    /// The HDF5 file's name, in HDF5 mode.
    pub fn file(&self) -> Option<&str> {
        self.h5.as_deref()
    }

    /// The arrays the HDF5 file must hold (none in inline mode).
    pub fn datasets(&self) -> &[Dataset] {
        &self.datasets
    }

    /// One `<DataItem>`: inline text, or a reference to `path` in the HDF5
    /// file (the values are computed only the first time a path is used).
    fn item(
        &mut self,
        w: &mut impl Write,
        path: &str,
        shape: &[usize],
        values: impl FnOnce() -> Values,
    ) -> io::Result<()> {
        let dims: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
        let dims = dims.join(" ");
        let kind = |v: &Values| match v {
            Values::F64(_) => "NumberType=\"Float\" Precision=\"8\"",
            Values::I64(_) => "NumberType=\"Int\" Precision=\"8\"",
            Values::I32(_) => "NumberType=\"Int\" Precision=\"4\"",
        };
        match &self.h5 {
            Some(file) => {
                let at = match self.datasets.iter().position(|d| d.path == path) {
                    Some(at) => at,
                    None => {
                        self.datasets.push(Dataset {
                            path: path.to_string(),
                            shape: shape.to_vec(),
                            values: values(),
                        });
                        self.datasets.len() - 1
                    }
                };
                let kind = kind(&self.datasets[at].values);
                writeln!(
                    w,
                    "<DataItem Dimensions=\"{dims}\" {kind} Format=\"HDF\">{file}:{path}</DataItem>"
                )
            }
            None => {
                let v = values();
                writeln!(
                    w,
                    "<DataItem Dimensions=\"{dims}\" {} Format=\"XML\">",
                    kind(&v)
                )?;
                let row = shape.get(1).copied().unwrap_or(1).max(1);
                fn lines<T: std::fmt::Display>(
                    w: &mut impl Write,
                    v: &[T],
                    row: usize,
                ) -> io::Result<()> {
                    for r in v.chunks(row) {
                        let mut first = true;
                        for x in r {
                            if !first {
                                write!(w, " ")?;
                            }
                            write!(w, "{x}")?;
                            first = false;
                        }
                        writeln!(w)?;
                    }
                    Ok(())
                }
                match &v {
                    Values::F64(x) => lines(w, x, row)?,
                    Values::I64(x) => lines(w, x, row)?,
                    Values::I32(x) => lines(w, x, row)?,
                }
                writeln!(w, "</DataItem>")
            }
        }
    }
}

fn head(w: &mut impl Write) -> io::Result<()> {
    writeln!(
        w,
        "<?xml version=\"1.0\"?>\n<Xdmf Version=\"3.0\" xmlns:xi=\"http://www.w3.org/2001/XInclude\">\n<Domain>"
    )
}

fn tail(w: &mut impl Write) -> io::Result<()> {
    writeln!(w, "</Domain>\n</Xdmf>")
}

impl CaseMesh {
    fn xdmf_geometry(&self, w: &mut impl Write, heavy: &mut Heavy) -> io::Result<()> {
        writeln!(w, "<Geometry GeometryType=\"XYZ\">")?;
        heavy.item(w, "/mesh/geometry", &[self.vertices.len(), 3], || {
            Values::F64(self.vertices.iter().flat_map(|p| [p.x, p.y, p.z]).collect())
        })?;
        writeln!(w, "</Geometry>")
    }

    /// A `<Topology>` of `cells` (`k` nodes each) at `path`, then the geometry.
    fn xdmf_cells<const K: usize>(
        &self,
        w: &mut impl Write,
        heavy: &mut Heavy,
        kind: &str,
        path: &str,
        cells: &[[u32; K]],
    ) -> io::Result<()> {
        let n = cells.len();
        writeln!(
            w,
            "<Topology TopologyType=\"{kind}\" NumberOfElements=\"{n}\" NodesPerElement=\"{K}\">"
        )?;
        heavy.item(w, path, &[n, K], || {
            Values::I64(cells.iter().flatten().map(|&v| v as i64).collect())
        })?;
        writeln!(w, "</Topology>")?;
        self.xdmf_geometry(w, heavy)
    }

    fn xdmf_tets(&self, w: &mut impl Write, heavy: &mut Heavy) -> io::Result<()> {
        self.xdmf_cells(w, heavy, "Tetrahedron", "/mesh/topology", &self.tets)
    }

    fn xdmf_triangles(&self, w: &mut impl Write, heavy: &mut Heavy) -> io::Result<()> {
        self.xdmf_cells(w, heavy, "Triangle", "/facets/topology", &self.faces)
    }

    fn xdmf_field(&self, w: &mut impl Write, heavy: &mut Heavy, f: &Field) -> io::Result<()> {
        let k = f.components.max(1);
        let count = f.data.len() / k;
        let (kind, shape) = match k {
            1 => ("Scalar", vec![count]),
            3 => ("Vector", vec![count, 3]),
            _ => ("Matrix", vec![count, k]),
        };
        let (center, dir) = match f.location {
            Location::Point => ("Node", "point"),
            Location::Cell => ("Cell", "cell"),
        };
        writeln!(
            w,
            "<Attribute Name=\"{}\" AttributeType=\"{kind}\" Center=\"{center}\">",
            f.name
        )?;
        heavy.item(w, &format!("/mesh/{dir}/{}", f.name), &shape, || {
            if integer(f) {
                Values::I32(f.data.iter().map(|&x| x.round() as i32).collect())
            } else {
                Values::F64(f.data.clone())
            }
        })?;
        writeln!(w, "</Attribute>")
    }

    fn xdmf_face_tag(&self, w: &mut impl Write, heavy: &mut Heavy, name: &str) -> io::Result<()> {
        let tags = if name == "boundary" {
            self.boundary_tags()
        } else {
            self.group_tags()
        };
        writeln!(
            w,
            "<Attribute Name=\"{name}\" AttributeType=\"Scalar\" Center=\"Cell\">"
        )?;
        heavy.item(w, &format!("/facets/{name}"), &[tags.len()], || {
            Values::I32(tags.iter().map(|&t| t as i32).collect())
        })?;
        writeln!(w, "</Attribute>")
    }

    /// `<name>.xdmf`: one grid `mesh` with the tetrahedra and every field,
    /// `region` first.
    pub fn write_xdmf(&self, mut w: impl Write, heavy: &mut Heavy) -> io::Result<()> {
        head(&mut w)?;
        writeln!(w, "<Grid Name=\"mesh\" GridType=\"Uniform\">")?;
        self.xdmf_tets(&mut w, heavy)?;
        let mut order: Vec<&Field> = self.fields.iter().collect();
        order.sort_by_key(|f| (f.location == Location::Point, f.name != "region"));
        for f in order {
            self.xdmf_field(&mut w, heavy, f)?;
        }
        writeln!(w, "</Grid>")?;
        tail(&mut w)
    }

    /// `<name>_facets.xdmf`: one grid `facets`, the boundary triangles with
    /// the tags `boundary` (each face's wall surface: lumen, serosa, inlet,
    /// outlet) and `groups` (each face's own physical group, as in the .msh).
    pub fn write_xdmf_facets(&self, mut w: impl Write, heavy: &mut Heavy) -> io::Result<()> {
        head(&mut w)?;
        writeln!(w, "<Grid Name=\"facets\" GridType=\"Uniform\">")?;
        self.xdmf_triangles(&mut w, heavy)?;
        self.xdmf_face_tag(&mut w, heavy, "boundary")?;
        self.xdmf_face_tag(&mut w, heavy, "groups")?;
        writeln!(w, "</Grid>")?;
        tail(&mut w)
    }

    /// `<name>_tags.xdmf`: one grid per tag, each with its tag as its only
    /// attribute: `regions` (the tetrahedra's region id, when the mesh has
    /// a `region` field), `boundary` and `groups` (the boundary triangles').
    pub fn write_xdmf_tags(&self, mut w: impl Write, heavy: &mut Heavy) -> io::Result<()> {
        head(&mut w)?;
        if let Some(region) = self.field("region") {
            writeln!(w, "<Grid Name=\"regions\" GridType=\"Uniform\">")?;
            self.xdmf_tets(&mut w, heavy)?;
            self.xdmf_field(&mut w, heavy, region)?;
            writeln!(w, "</Grid>")?;
        }
        for tag in ["boundary", "groups"] {
            writeln!(w, "<Grid Name=\"{tag}\" GridType=\"Uniform\">")?;
            self.xdmf_triangles(&mut w, heavy)?;
            self.xdmf_face_tag(&mut w, heavy, tag)?;
            writeln!(w, "</Grid>")?;
        }
        tail(&mut w)
    }
}

/// The `Format="HDF"` references (`file:/path`) of an XDMF text, with the
/// dimensions each declares.
pub fn hdf_references(text: &str) -> Vec<(String, String, Vec<usize>)> {
    let mut out = Vec::new();
    let mut rest = text;
    while let Some(at) = rest.find("<DataItem") {
        rest = &rest[at..];
        let Some(open) = rest.find('>') else { break };
        let tag = &rest[..open];
        let Some(close) = rest.find("</DataItem>") else {
            break;
        };
        if tag.contains("Format=\"HDF\"") {
            let body = rest[open + 1..close].trim();
            let dims = tag
                .split("Dimensions=\"")
                .nth(1)
                .and_then(|s| s.split('"').next())
                .map(|s| {
                    s.split_whitespace()
                        .filter_map(|x| x.parse().ok())
                        .collect()
                })
                .unwrap_or_default();
            if let Some((file, path)) = body.split_once(':') {
                out.push((file.to_string(), path.to_string(), dims));
            }
        }
        rest = &rest[close..];
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::samples::{swept_annulus_tets, Centreline};

    fn mesh() -> CaseMesh {
        let m = swept_annulus_tets(&Centreline::Straight { length: 2.0 }, 1.0, 1.3, 1, 8, 4);
        let region: Vec<u32> = (0..m.tets.len()).map(|c| (c % 2) as u32).collect();
        let fields = vec![
            Field {
                name: "region".into(),
                location: Location::Cell,
                components: 1,
                data: region.iter().map(|&r| r as f64).collect(),
            },
            Field {
                name: "fibre_l".into(),
                location: Location::Point,
                components: 3,
                data: (0..3 * m.vertices.len()).map(|i| i as f64 * 0.5).collect(),
            },
            Field {
                name: "fibre_l".into(),
                location: Location::Cell,
                components: 3,
                data: vec![1.0; 3 * m.tets.len()],
            },
        ];
        CaseMesh::assemble(&m, &region, &["healthy", "patch"], &[], fields)
    }

    /// In HDF5 mode every data item names a dataset of the declared shape,
    /// shared arrays are stored once, and a point field and a cell field of
    /// the same name do not collide; inline mode writes the same grids with
    /// the values in the text.
    #[test]
    fn hdf5_mode_references_one_dataset_per_array_with_its_shape() {
        let c = mesh();
        let mut heavy = Heavy::hdf5("mesh.h5");
        let (mut a, mut b, mut t) = (Vec::new(), Vec::new(), Vec::new());
        c.write_xdmf(&mut a, &mut heavy).unwrap();
        c.write_xdmf_facets(&mut b, &mut heavy).unwrap();
        c.write_xdmf_tags(&mut t, &mut heavy).unwrap();
        let paths: Vec<&str> = heavy.datasets().iter().map(|d| d.path.as_str()).collect();
        let mut unique = paths.clone();
        unique.sort_unstable();
        unique.dedup();
        assert_eq!(unique.len(), paths.len(), "{paths:?}");
        for p in [
            "/mesh/point/fibre_l",
            "/mesh/cell/fibre_l",
            "/mesh/cell/region",
        ] {
            assert!(paths.contains(&p), "{p} in {paths:?}");
        }
        for text in [&a, &b, &t] {
            let text = std::str::from_utf8(text).unwrap();
            let refs = hdf_references(text);
            assert!(!refs.is_empty());
            for (file, path, dims) in refs {
                assert_eq!(file, "mesh.h5");
                let d = heavy.datasets().iter().find(|d| d.path == path).unwrap();
                assert_eq!(d.shape, dims, "{path}");
                let len = match &d.values {
                    Values::F64(v) => v.len(),
                    Values::I64(v) => v.len(),
                    Values::I32(v) => v.len(),
                };
                assert_eq!(len, dims.iter().product::<usize>(), "{path}");
            }
        }
        let region = heavy
            .datasets()
            .iter()
            .find(|d| d.path == "/mesh/cell/region")
            .unwrap();
        assert!(matches!(&region.values, Values::I32(v) if v.contains(&1) && v.contains(&0)));
        // the tags file: one grid per tag, each with one attribute
        let t = std::str::from_utf8(&t).unwrap();
        for g in ["regions", "boundary", "groups"] {
            let at = t.find(&format!("<Grid Name=\"{g}\"")).unwrap();
            let grid = &t[at..at + t[at..].find("</Grid>").unwrap()];
            assert_eq!(grid.matches("<Attribute ").count(), 1, "{g}");
        }
        // inline: no references, and the same number of data items
        let mut inline = Heavy::inline();
        let mut a2 = Vec::new();
        c.write_xdmf(&mut a2, &mut inline).unwrap();
        let a2 = std::str::from_utf8(&a2).unwrap();
        assert!(hdf_references(a2).is_empty() && inline.datasets().is_empty());
        assert_eq!(
            a2.matches("<DataItem").count(),
            std::str::from_utf8(&a)
                .unwrap()
                .matches("<DataItem")
                .count()
        );
        assert!(a2.contains("Format=\"XML\""));
    }
}
