//! HDF5 heavy data of the bundle's XDMF files (`mesh.h5`), through Debian's
//! libhdf5. Built with the `hdf5` feature (the default); without it a
//! bundle can only be written with `bundle.heavy_data = "inline"`.

use crate::error::{Error, Result};
use gut_mesh::xdmf::Dataset;
use std::path::Path;

/// Whether this build writes and reads HDF5.
pub const AVAILABLE: bool = cfg!(feature = "hdf5");

/// Write `datasets` (paths inside the file, e.g. `/mesh/geometry`) as a new
/// HDF5 file at `path`.
#[cfg(feature = "hdf5")]
pub fn write(path: &Path, datasets: &[Dataset]) -> Result<()> {
    use gut_mesh::xdmf::Values;
    let fail = |e: hdf5_metno::Error| {
        Error::internal(format!("cannot write HDF5 file `{}`: {e}", path.display()))
    };
    let file = hdf5_metno::File::create(path).map_err(fail)?;
    for d in datasets {
        let name = d.path.trim_start_matches('/');
        let shape = d.shape.clone();
        match &d.values {
            Values::F64(v) => file
                .new_dataset::<f64>()
                .shape(shape)
                .create(name)
                .and_then(|ds| ds.write_raw(v)),
            Values::I64(v) => file
                .new_dataset::<i64>()
                .shape(shape)
                .create(name)
                .and_then(|ds| ds.write_raw(v)),
            Values::I32(v) => file
                .new_dataset::<i32>()
                .shape(shape)
                .create(name)
                .and_then(|ds| ds.write_raw(v)),
        }
        .map_err(fail)?;
    }
    file.close().map_err(fail)
}

#[cfg(not(feature = "hdf5"))]
pub fn write(path: &Path, _datasets: &[Dataset]) -> Result<()> {
    Err(Error::input(format!(
        "cannot write `{}`: this build of pipeline has no HDF5 support; set `bundle.heavy_data = \"inline\"` (--set bundle.heavy_data=inline), or rebuild with the default features and Debian's libhdf5-dev",
        path.display()
    )))
}

/// The shape of dataset `name` (a path inside the file) of the HDF5 file
/// at `path`, or why it cannot be read.
#[cfg(feature = "hdf5")]
pub fn shape(path: &Path, name: &str) -> std::result::Result<Vec<usize>, String> {
    let file = hdf5_metno::File::open(path).map_err(|e| e.to_string())?;
    let ds = file
        .dataset(name.trim_start_matches('/'))
        .map_err(|_| format!("has no dataset `{name}`"))?;
    Ok(ds.shape())
}

#[cfg(not(feature = "hdf5"))]
pub fn shape(_path: &Path, _name: &str) -> std::result::Result<Vec<usize>, String> {
    Err("cannot be checked: this build of pipeline has no HDF5 support".into())
}

/// All finite: the f64 dataset `name` of the file at `path` holds no NaN
/// or infinity (`Ok(false)` if it does; other types are always finite).
#[cfg(feature = "hdf5")]
pub fn all_finite(path: &Path, name: &str) -> std::result::Result<bool, String> {
    let file = hdf5_metno::File::open(path).map_err(|e| e.to_string())?;
    let ds = file
        .dataset(name.trim_start_matches('/'))
        .map_err(|_| format!("has no dataset `{name}`"))?;
    if ds.dtype().map_err(|e| e.to_string())?.is::<f64>() {
        let v: Vec<f64> = ds.read_raw().map_err(|e| e.to_string())?;
        return Ok(v.iter().all(|x| x.is_finite()));
    }
    Ok(true)
}

#[cfg(not(feature = "hdf5"))]
pub fn all_finite(_path: &Path, _name: &str) -> std::result::Result<bool, String> {
    Err("cannot be checked: this build of pipeline has no HDF5 support".into())
}

#[cfg(all(test, feature = "hdf5"))]
mod tests {
    use super::*;
    use gut_mesh::xdmf::Values;

    /// What is written is read back: shapes, values, nested paths.
    #[test]
    fn datasets_round_trip_with_their_shapes() {
        let t = tempfile::tempdir().unwrap();
        let p = t.path().join("m.h5");
        let data = vec![
            Dataset {
                path: "/mesh/geometry".into(),
                shape: vec![2, 3],
                values: Values::F64(vec![0.0, 1.0, 2.0, 3.0, 4.0, f64::NAN]),
            },
            Dataset {
                path: "/mesh/cell/region".into(),
                shape: vec![3],
                values: Values::I32(vec![0, 1, 4]),
            },
            Dataset {
                path: "/facets/topology".into(),
                shape: vec![1, 3],
                values: Values::I64(vec![0, 1, 2]),
            },
        ];
        write(&p, &data).unwrap();
        assert_eq!(shape(&p, "/mesh/geometry").unwrap(), vec![2, 3]);
        assert_eq!(shape(&p, "/mesh/cell/region").unwrap(), vec![3]);
        assert!(shape(&p, "/mesh/nothing").is_err());
        assert_eq!(all_finite(&p, "/mesh/geometry"), Ok(false));
        assert_eq!(all_finite(&p, "/facets/topology"), Ok(true));
        let f = hdf5_metno::File::open(&p).unwrap();
        let r: Vec<i32> = f.dataset("mesh/cell/region").unwrap().read_raw().unwrap();
        assert_eq!(r, vec![0, 1, 4]);
    }
}
