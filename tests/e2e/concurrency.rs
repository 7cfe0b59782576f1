//! Two commands on one case: a lock refuses or waits clearly, two makes of a new case both succeed, readers wait for a writer, and a case removed under a waiting make is made anew.

use super::*;

#[test]
fn a_second_run_on_a_locked_case_refuses_clearly() {
    let t = tempfile::tempdir().unwrap();
    copy_sample(t.path(), "colon_short.stl");
    run(t.path(), &["make", "colon_short.stl", "--out", "c.case"]).ok();
    let lock = std::fs::OpenOptions::new()
        .write(true)
        .open(t.path().join("c.case").join(".lock"))
        .unwrap();
    lock.lock().unwrap();
    let r = run(
        t.path(),
        &["run", "repair", "c.case", "--force", "--no-wait"],
    );
    assert_ne!(r.code, 0);
    assert!(
        r.stderr.contains("another `pipeline` run is working on"),
        "{}",
        r.stderr
    );
    drop(lock);
    run(
        t.path(),
        &["run", "repair", "c.case", "--force", "--no-wait"],
    )
    .ok();
}

/// Two `make` on one new case at once: the second waits for the first's
/// lock and then reuses its work, instead of calling the folder "not a case".
/// A folder left holding only a lock (a run killed before writing its
/// configuration) is still a new case.
#[test]
fn concurrent_makes_on_a_new_case_both_succeed() {
    let tmp = tempfile::tempdir().unwrap();
    let stl = copy_sample(tmp.path(), "colon_short.stl");
    for trial in 0..3 {
        let out = format!("c{trial}.case");
        let args = [
            "make",
            stl.to_str().unwrap(),
            "--out",
            &out,
            "--until",
            "open",
            "-q",
        ];
        let spawn = || {
            Command::new(env!("CARGO_BIN_EXE_pipeline"))
                .current_dir(tmp.path())
                .args(args)
                .stderr(std::process::Stdio::piped())
                .spawn()
                .unwrap()
        };
        let (a, b) = (spawn(), spawn());
        for c in [a, b] {
            let o = c.wait_with_output().unwrap();
            assert_eq!(
                o.status.code(),
                Some(0),
                "{}",
                String::from_utf8_lossy(&o.stderr)
            );
        }
    }
    let left = tmp.path().join("left.case");
    std::fs::create_dir(&left).unwrap();
    std::fs::write(left.join(".lock"), "pid 1").unwrap();
    run(
        tmp.path(),
        &[
            "make",
            stl.to_str().unwrap(),
            "--out",
            "left.case",
            "--until",
            "ingest",
        ],
    )
    .ok();
    // a folder with anything else in it is still refused
    let other = tmp.path().join("other");
    std::fs::create_dir(&other).unwrap();
    std::fs::write(other.join("notes.txt"), "mine").unwrap();
    let r = run(
        tmp.path(),
        &[
            "make",
            stl.to_str().unwrap(),
            "--out",
            "other",
            "--until",
            "ingest",
        ],
    );
    assert_eq!(r.code, 2, "{}", r.stderr);
    assert!(r.stderr.contains("not a case"), "{}", r.stderr);
    assert!(other.join("notes.txt").exists());
}

#[test]
fn readers_wait_for_a_writer_and_do_not_block_each_other() {
    if !gmsh_available() {
        return;
    }
    let t = tempfile::tempdir().unwrap();
    copy_sample(t.path(), "colon_short.stl");
    run(t.path(), &["make", "colon_short.stl", "--out", "c.case"]).ok();
    let lock_path = t.path().join("c.case").join(".lock");
    // a second reader holds a shared lock: check still runs at once
    let shared = std::fs::File::open(&lock_path).unwrap();
    shared.lock_shared().unwrap();
    run(t.path(), &["check", "c.case"]).ok();
    drop(shared);
    // a writer holds the exclusive lock: check waits for it, and says so
    let writer = std::fs::OpenOptions::new()
        .write(true)
        .open(&lock_path)
        .unwrap();
    writer.lock().unwrap();
    let child = Command::new(env!("CARGO_BIN_EXE_pipeline"))
        .current_dir(t.path())
        .args(["check", "c.case"])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(std::time::Duration::from_millis(1500));
    let mut child = child;
    assert!(
        child.try_wait().unwrap().is_none(),
        "check did not wait for the writer"
    );
    drop(writer);
    let out = child.wait_with_output().unwrap();
    assert!(out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("waiting for it to finish before reading"),
        "{err}"
    );
}

/// `clean --all` deletes the case while it holds the lock; a `make` that was
/// waiting for that lock then finds the case gone and builds it anew.
#[test]
fn a_make_waiting_while_the_case_is_removed_starts_it_anew() {
    let t = tempfile::tempdir().unwrap();
    copy_sample(t.path(), "colon_short.stl");
    let args = [
        "make",
        "colon_short.stl",
        "--out",
        "c.case",
        "--until",
        "repair",
    ];
    run(t.path(), &args).ok();
    let case = t.path().join("c.case");
    // stand in for `clean --all`: hold the lock, start a make, delete the
    // case under the lock, then release it
    let lock = std::fs::OpenOptions::new()
        .write(true)
        .open(case.join(".lock"))
        .unwrap();
    lock.lock().unwrap();
    let child = Command::new(env!("CARGO_BIN_EXE_pipeline"))
        .current_dir(t.path())
        .args(args)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(std::time::Duration::from_millis(1000));
    std::fs::remove_dir_all(&case).unwrap();
    drop(lock);
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(err.contains("waiting"), "{err}");
    assert!(case.join("pipeline.toml").is_file(), "{err}");
    assert!(
        case.join("stages")
            .join("repair")
            .join("surface.bin")
            .is_file(),
        "{err}"
    );
    // and `clean --all` itself removes the case
    run(t.path(), &["clean", "c.case", "--all"]).ok();
    assert!(!case.exists());
}
