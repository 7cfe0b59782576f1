//! Any bytes handed to the surface readers must give a surface or a
//! `ReadError`, never a panic, a hang or an allocation sized by a lying
//! header. Run: `cargo fuzz run read_surface` (from `fuzz/`; seed corpus in
//! `../tests/data/bad` and `../samples`).
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    for ext in [None, Some("stl"), Some("obj"), Some("vtk"), Some("vtp")] {
        if let Ok((s, _)) = stages::io::read_surface(data, ext) {
            assert!(!s.triangles.is_empty());
            assert!(s.triangles.iter().flatten().all(|&v| (v as usize) < s.vertices.len()));
        }
    }
});
