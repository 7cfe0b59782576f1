//! The workspace's dependency arrows run one way (ARCHITECTURE.md):
//! `pipeline → {stages, solver} → fem → mesh`, and faer and METIS are used by `fem`
//! alone. Read from `cargo metadata`, so a crate that declares a dependency
//! against the arrows fails here, whatever its code does with it.

use serde_json::Value;
use std::collections::{BTreeMap, BTreeSet};
use std::process::Command;

/// Each workspace crate and the workspace crates it may depend on.
const ALLOWED: &[(&str, &[&str])] = &[
    ("gut-mesh", &[]),
    ("gut-fem", &["gut-mesh"]),
    ("gut-stages", &["gut-mesh", "gut-fem"]),
    ("gut-solver", &["gut-mesh", "gut-fem"]),
    (
        "gut-pipeline",
        &["gut-mesh", "gut-fem", "gut-stages", "gut-solver"],
    ),
];

/// External crates only one workspace crate may use.
const ONLY_IN: &[(&str, &str)] = &[("faer", "gut-fem"), ("metis-sys", "gut-fem")];

fn metadata() -> Value {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let manifest = concat!(env!("CARGO_MANIFEST_DIR"), "/../Cargo.toml");
    let out = Command::new(cargo)
        .args([
            "metadata",
            "--format-version",
            "1",
            "--no-deps",
            "--offline",
        ])
        .args(["--manifest-path", manifest])
        .output()
        .expect("cargo metadata runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
fn workspace_crates_depend_only_along_the_arrows() {
    let meta = metadata();
    let allowed: BTreeMap<&str, BTreeSet<&str>> = ALLOWED
        .iter()
        .map(|(k, v)| (*k, v.iter().copied().collect()))
        .collect();
    let packages = meta["packages"].as_array().unwrap();
    let members: BTreeSet<&str> = packages
        .iter()
        .map(|p| p["name"].as_str().unwrap())
        .collect();
    assert_eq!(
        members,
        allowed.keys().copied().collect::<BTreeSet<_>>(),
        "a workspace crate was added or removed: give it its place in ALLOWED and ARCHITECTURE.md"
    );
    let mut wrong = Vec::new();
    for p in packages {
        let name = p["name"].as_str().unwrap();
        for d in p["dependencies"].as_array().unwrap() {
            let dep = d["name"].as_str().unwrap();
            if members.contains(dep) && !allowed[name].contains(dep) {
                wrong.push(format!("{name} → {dep}"));
            }
            for (ext, owner) in ONLY_IN {
                if dep == *ext && name != *owner {
                    wrong.push(format!("{name} → {dep} (only {owner} may use it)"));
                }
            }
        }
    }
    assert!(
        wrong.is_empty(),
        "dependencies against the arrows: {wrong:?}"
    );
}

/// The rule itself: the allowed graph has no cycle (each crate only
/// depends on crates listed before it).
#[test]
fn the_allowed_arrows_run_one_way() {
    for (i, (name, deps)) in ALLOWED.iter().enumerate() {
        let before: BTreeSet<&str> = ALLOWED[..i].iter().map(|(n, _)| *n).collect();
        for d in *deps {
            assert!(before.contains(d), "{name} → {d} points back up");
        }
    }
}
