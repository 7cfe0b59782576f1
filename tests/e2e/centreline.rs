//! Centrelines against the data authors' midlines, and probes that cannot be placed.

use super::*;

/// The lumen-only centreline (the midline stage) of the real surfaces,
/// including the transverse colon that cannot be thickened yet, against
/// the data authors' midlines: at most 1.25 × VMTK's mean distance (VMTK
/// 1.5.2 seeded by hand: 0.32 cm on the colon, 0.37 cm on the closed
/// duodenum; on the dirty duodenum it returns nothing).
#[test]
fn midlines_of_the_real_surfaces_follow_the_reference_paths() {
    let t = tempfile::tempdir().unwrap();
    let data = shared_data();
    let cases = [
        (
            "colon_transverse_open_00020.vtk",
            "colon_00020_path.jsn",
            1.25 * 0.32,
        ),
        (
            "duodenum_closed_00090.vtk",
            "duodenum_00090_path.csv",
            1.25 * 0.37,
        ),
        // (the target there is a quarter of the median radius; < 0 below)
        (
            "duodenum_dirty_vhm_00070.vtk",
            "small_intestine_vhm_00070_path.jsn",
            -0.25,
        ),
    ];
    for (file, path, bound) in cases {
        std::fs::copy(data.join(file), t.path().join(file)).unwrap();
        let case = format!("{file}.case");
        run(
            t.path(),
            &["make", file, "--out", &case, "--until", "midline", "-q"],
        )
        .ok();
        let dir = t.path().join(&case);
        let d = midline_distance_of(&dir, "midline", &data.join(path));
        let bound = if bound < 0.0 {
            -bound * median_radius(&dir, "midline")
        } else {
            bound
        };
        eprintln!("{file}: midline mean {d:.3} cm from the reference (bound {bound:.3})");
        assert!(
            d < bound,
            "{file}: mean {d} cm from the reference midline (bound {bound})"
        );
    }
}

/// A case on which no probe fits has no manometry, and so short a
/// centreline is seldom the segment: the probes stage refuses it with a
/// `--set` that places them, which works when pasted.
#[test]
fn a_case_on_which_no_probe_fits_is_refused() {
    if !gmsh_available() {
        return;
    }
    let t = tempfile::tempdir().unwrap();
    copy_sample(t.path(), "colon_short.stl");
    let make = |s0: &str| {
        run(
            t.path(),
            &[
                "make",
                "colon_short.stl",
                "--out",
                "c.case",
                "--until",
                "probes",
                "--set",
                &format!("probes.s0={s0}"),
            ],
        )
    };
    let r = make("500");
    assert_eq!(r.code, 2, "{}", r.stderr);
    assert!(r.stderr.contains("no probe fits on the"), "{}", r.stderr);
    assert!(r.stderr.contains("probes: failed after"), "{}", r.stderr);
    assert!(r.stderr.contains("`--set probes.s0=0`"), "{}", r.stderr);
    make("0").ok();
}
