//! Helpers shared by the end-to-end tests: the stage binaries, scratch scenes, runs.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

pub fn bin(name: &str) -> PathBuf {
    match name {
        "surfelize" => PathBuf::from(env!("CARGO_BIN_EXE_surfelize")),
        "pbgi-dump" => PathBuf::from(env!("CARGO_BIN_EXE_pbgi-dump")),
        "bake-direct" => PathBuf::from(env!("CARGO_BIN_EXE_bake-direct")),
        "build-tree" => PathBuf::from(env!("CARGO_BIN_EXE_build-tree")),
        "gather" => PathBuf::from(env!("CARGO_BIN_EXE_gather")),
        "pbgi-reference" => PathBuf::from(env!("CARGO_BIN_EXE_pbgi-reference")),
        "pbgi-compare" => PathBuf::from(env!("CARGO_BIN_EXE_pbgi-compare")),
        "pbgi-export" => PathBuf::from(env!("CARGO_BIN_EXE_pbgi-export")),
        "pbgi-report" => PathBuf::from(env!("CARGO_BIN_EXE_pbgi-report")),
        other => panic!("unknown binary {other}"),
    }
}

/// The repository root (the workspace).
pub fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().expect("stages/ has a parent").to_owned()
}

pub struct Run {
    pub status: i32,
    pub stdout: String,
    pub stderr: String,
}

pub fn run(name: &str, args: &[&str], cwd: &Path) -> Run {
    let out: Output = Command::new(bin(name)).args(args).current_dir(cwd).output().expect("binary runs");
    Run {
        status: out.status.code().unwrap_or(-1),
        stdout: String::from_utf8_lossy(&out.stdout).into_owned(),
        stderr: String::from_utf8_lossy(&out.stderr).into_owned(),
    }
}

/// Runs surfelize, bake-direct and build-tree in `cwd` on `scene_toml` into `out`
/// (quietly), failing the test with the stage's stderr if one fails.
pub fn bake(cwd: &Path, scene_toml: &str, out: &str) {
    bake_with(cwd, scene_toml, out, &[]);
}

/// [`bake`] with more surfelize flags (e.g. `--count N`).
pub fn bake_with(cwd: &Path, scene_toml: &str, out: &str, surfelize: &[&str]) {
    let mut surfelize_args = vec![scene_toml, "-o", out, "-q"];
    surfelize_args.extend_from_slice(surfelize);
    for (stage, args) in
        [("surfelize", surfelize_args), ("bake-direct", vec![out, "-q"]), ("build-tree", vec![out, "-q"])]
    {
        let r = run(stage, &args, cwd);
        assert_eq!(r.status, 0, "{stage}: {}", r.stderr);
    }
}

/// A scratch folder with a unit-quad OBJ, its MTL and a scene.toml (`extra` appended).
pub fn quad_scene(extra: &str) -> tempfile::TempDir {
    let d = tempfile::tempdir().expect("temp dir");
    write(d.path(), "quad.mtl", "newmtl white\nKd 0.8 0.8 0.8\n");
    write(d.path(), "quad.obj", "mtllib quad.mtl\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nusemtl white\nf 1 2 3 4\n");
    write(d.path(), "scene.toml", &format!("[[geometry]]\nobj = \"quad.obj\"\n[bake]\nsurfel_count = 500\n{extra}"));
    d
}

pub fn write(dir: &Path, name: &str, text: &str) {
    std::fs::write(dir.join(name), text).expect("write scratch file");
}

/// Files under `dir` (recursively), sorted; empty if it does not exist.
pub fn files_under(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_owned()];
    while let Some(d) = stack.pop() {
        let Ok(entries) = std::fs::read_dir(&d) else {
            continue;
        };
        for e in entries.flatten() {
            let p = e.path();
            if p.is_dir() { stack.push(p) } else { out.push(p) }
        }
    }
    out.sort();
    out
}

/// Asserts a failed run: non-zero exit, one error line naming `file` and containing `what`.
pub fn assert_clean_failure(r: &Run, file: &str, what: &str) {
    assert_ne!(r.status, 0, "expected failure, stdout: {}", r.stdout);
    let errors: Vec<&str> = r.stderr.lines().filter(|l| l.contains("error")).collect();
    assert_eq!(errors.len(), 1, "expected one error line, got:\n{}", r.stderr);
    assert!(errors[0].contains(file), "error line does not name {file}: {}", errors[0]);
    assert!(errors[0].contains(what), "error line does not say `{what}`: {}", errors[0]);
    assert!(!r.stderr.contains("panicked"), "panic: {}", r.stderr);
}
