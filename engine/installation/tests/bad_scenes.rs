//! Broken variants of the shipped scenes, as a fuzzer found them (issue "leave it running
//! for weeks"): each is refused by `noctiluca check` with exit 2 and an error that names
//! the field and the value or the limit, never a panic, an abort or a hang.
use std::path::Path;
use std::process::Command;

fn check(dir: &Path, name: &str, text: &str) -> (Option<i32>, String) {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    check_file(&p)
}

fn check_file(p: &Path) -> (Option<i32>, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_noctiluca"))
        .args(["check"])
        .arg(p)
        .env_remove("RUST_LOG")
        .output()
        .unwrap();
    (
        out.status.code(),
        format!(
            "{}{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        ),
    )
}

/// Asserts exit 2 and that the output has every one of `says`.
fn refused(dir: &Path, name: &str, text: &str, says: &[&str]) {
    let (code, out) = check(dir, name, text);
    assert_eq!(code, Some(2), "{name}: {out}");
    for s in says {
        assert!(out.contains(s), "{name}: no {s:?} in:\n{out}");
    }
}

const WATER: &str = "effects = [\"water\"]\n";

#[test]
fn memory_a_scene_implies_is_bounded_at_check() {
    let d = tempfile::tempdir().unwrap();
    let d = d.path();
    // Walls of a huge tank: the water is small, the walls are not.
    refused(
        d,
        "walls.toml",
        &format!(
            "{WATER}[tank]\nmax = [1000, 1000, 1000]\n[[water.block]]\nmax = [0.1, 0.1, 0.1]\n"
        ),
        &["`water.spacing`", "in the tank's walls", "at most 4000000"],
    );
    // Props sampled at the water's spacing: one far too large a prop, and many props
    // each of which fits but that together exceed the budget.
    let props_at = |spacing: f32, props: &str| {
        format!(
            "effects = [\"water\", \"props\"]\n[tank]\nmax = [4, 4, 4]\n\
             [water]\nspacing = {spacing}\n[[water.block]]\nmax = [0.1, 0.1, 0.1]\n{props}"
        )
    };
    let props = |props: &str| props_at(0.02, props);
    refused(
        d,
        "big_prop.toml",
        &props_at(0.01, "[[props.prop]]\nshape = \"ball\"\nradius = 1.9\n"),
        &[
            "`props.prop[0].shape`",
            "prop `prop0` spans",
            "cells of the water's 0.01 m spacing",
        ],
    );
    let many: String = (0..40)
        .map(|_| "[[props.prop]]\nshape = \"ball\"\nradius = 1\n".to_string())
        .collect();
    let (code, out) = check(d, "many_props.toml", &props(&many));
    assert_eq!(code, Some(2), "{out}");
    // Said once, at the prop that takes the scene past the budget, with what it holds.
    assert_eq!(out.matches("error:").count(), 1, "{out}");
    for says in [
        "`props.prop[",
        "water, ",
        "in the tank's walls",
        "in prop `prop0`",
        "at most 4000000 in all",
    ] {
        assert!(out.contains(says), "no {says:?} in:\n{out}");
    }
    // Bounds beyond any tank, and infinite in f32.
    for v in ["1e30", "1e39"] {
        refused(
            d,
            "bounds.toml",
            &format!("{WATER}[tank]\nmax = [{v}, 1, 1]\n"),
            &["`tank.max[0]`", "out of range", "[-1000, 1000]"],
        );
    }
    // A touch grid of billions of cells.
    refused(
        d,
        "cell.toml",
        "effects = [\"water\", \"stereo\"]\n[stereo]\ncell = 0.0011\n",
        &["`stereo.cell`", "touch-grid cells", "at most 8000000"],
    );
}

#[test]
fn files_are_read_within_limits() {
    let d = tempfile::tempdir().unwrap();
    let d = d.path();
    let prop = |mesh: &str| {
        format!(
            "effects = [\"water\", \"props\"]\n[[props.prop]]\nname = \"m\"\nshape = \"mesh\"\nmesh = {mesh:?}\n"
        )
    };
    refused(
        d,
        "zero.toml",
        &prop("/dev/zero"),
        &["`props.prop[0].mesh`", "not a regular file"],
    );
    std::fs::write(
        d.join("huge.ply"),
        "ply\nformat ascii 1.0\nelement vertex 1000000000000000000\nproperty float x\nproperty float y\nproperty float z\nend_header\n0 0 0\n",
    )
    .unwrap();
    refused(
        d,
        "ply.toml",
        &prop("huge.ply"),
        &["huge.ply", "at most 1000000 vertices"],
    );
    // A scene file of 2 MB is not read; one of many unknown keys lists 50 errors.
    let big = d.join("big.toml");
    std::fs::write(&big, "x = 1\n".repeat(350_000)).unwrap();
    let (code, out) = check_file(&big);
    assert_eq!(code, Some(2), "{out}");
    assert!(out.contains("a scene file has at most 1048576"), "{out}");
    let keys: String = (0..5000).map(|i| format!("unknown_{i} = 1\n")).collect();
    let (code, out) = check(d, "keys.toml", &format!("{WATER}{keys}"));
    assert_eq!(code, Some(2));
    assert!(out.contains("… and 4950 more errors not shown"), "{out}");
    assert!(out.lines().count() < 60, "{} lines", out.lines().count());
}

#[test]
fn what_failed_at_start_is_found_at_check() {
    let d = tempfile::tempdir().unwrap();
    let d = d.path();
    refused(
        d,
        "outside.toml",
        "effects = [\"water\", \"props\"]\n[[props.prop]]\nname = \"ball\"\nshape = \"ball\"\nradius = 0.1\nposition = [0.05, 0.3, 0.2]\n",
        &[
            "`props.prop[0].position`",
            "prop `ball`",
            "outside the tank",
        ],
    );
    std::fs::create_dir(d.join("rec")).unwrap();
    refused(
        d,
        "record.toml",
        "effects = [\"water\", \"sound\"]\n[sound]\nrecord = \"rec\"\n",
        &["`sound.record`", "is a folder"],
    );
    for outside in ["/tmp/anywhere.jsonl", "../up.jsonl"] {
        refused(
            d,
            "record-outside.toml",
            &format!("effects = [\"water\", \"sound\"]\n[sound]\nrecord = {outside:?}\n"),
            &["`sound.record`", "inside the scene file's folder"],
        );
    }
    refused(
        d,
        "service.toml",
        &format!(
            "effects = [\"water\", \"stereo\"]\n[stereo]\nservice = {:?}\n",
            "x".repeat(300)
        ),
        &["`stereo.service`", "1 to 255 characters"],
    );
}

#[test]
fn legal_values_that_would_stall_are_refused_or_warned_with_their_cost() {
    let d = tempfile::tempdir().unwrap();
    let d = d.path();
    let block = "[[water.block]]\nmax = [0.4, 0.4, 0.4]\n";
    refused(
        d,
        "overlap.toml",
        &format!("{WATER}{block}[[water.block]]\nmin = [0.2, 0, 0]\nmax = [0.6, 0.4, 0.4]\n"),
        &[
            "`water.block[1].min`",
            "overlaps block 0",
            "twice as densely",
        ],
    );
    refused(
        d,
        "hundred.toml",
        &format!("{WATER}{}", block.repeat(100)),
        &["overlaps block 0"],
    );
    let warned = |name: &str, text: &str, says: &[&str]| {
        let (code, out) = check(d, name, text);
        assert_eq!(code, Some(0), "{name}: {out}");
        assert!(out.contains("warning(s) above"), "{name}: {out}");
        for s in says {
            assert!(out.contains(s), "{name}: no {s:?} in:\n{out}");
        }
    };
    warned(
        "dt.toml",
        &format!("{WATER}[water]\ndt_max = 1e-30\nmax_substeps = 100000\n"),
        &[
            "`water.dt_max`",
            "100000 substeps a frame",
            "particle-substeps a frame",
        ],
    );
    warned(
        "spacing.toml",
        &format!("{WATER}[tank]\nmax = [0.6, 0.4, 0.4]\n[water]\nspacing = 0.004\n"),
        &["`water.spacing`", "particle-substeps a frame"],
    );
    warned(
        "iterations.toml",
        &format!(
            "{WATER}[water]\nsolver = \"dfsph\"\nmin_iterations = 10000\nmax_iterations = 10000\n"
        ),
        &["`water.min_iterations`", "10000 pressure iterations"],
    );
}

/// Pattern files are run by `check` under the load time limit: one that sleeps at load,
/// or ends the process, is an error there, not an "ok" that runs the defaults or exits 0.
#[test]
fn a_pattern_that_hangs_or_exits_at_load_is_an_error_at_check() {
    let d = tempfile::tempdir().unwrap();
    let d = d.path();
    let scene =
        "effects = [\"water\", \"glow\"]\n[water]\nspacing = 0.05\n[glow]\npattern = \"p.py\"\n";
    for (body, says) in [
        (
            "import time\ntime.sleep(30)\n",
            "did not finish loading within",
        ),
        ("import os\nos._exit(0)\n", "os._exit(0) called"),
    ] {
        std::fs::write(
            d.join("p.py"),
            format!("import noctiluca as nl\n{body}pattern = nl.Pattern('p')\n"),
        )
        .unwrap();
        let t0 = std::time::Instant::now();
        refused(d, "pattern.toml", scene, &["`glow.pattern`", says]);
        assert!(t0.elapsed().as_secs() < 10, "check took {:?}", t0.elapsed());
    }
}
