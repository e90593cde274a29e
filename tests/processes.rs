//! Interrupted and concurrent runs of the stage binaries: a stage killed with SIGKILL at
//! many moments (some while its archive is half written) leaves the previous archive
//! byte-identical, or the complete new one, and nothing but temporaries that the next run
//! removes; two pipelines of different scenes run in parallel give the bytes they give
//! one after the other.

mod common;
use common::*;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// The Cornell box OBJ in `dir/scene` with `extra` appended to its scene.toml.
fn cornell(dir: &Path, extra: &str) {
    let scene = dir.join("scene");
    std::fs::create_dir_all(&scene).unwrap();
    for f in ["cornell-box.obj", "cornell-box.mtl"] {
        std::fs::copy(root().join("scenes/cornell-box").join(f), scene.join(f)).unwrap();
    }
    write(&scene, "scene.toml", &format!("[[geometry]]\nobj = \"cornell-box.obj\"\n{extra}"));
}

fn ok(stage: &str, args: &[&str], cwd: &Path) {
    let r = run(stage, args, cwd);
    assert_eq!(r.status, 0, "{stage} {args:?}: {}", r.stderr);
}

fn spawn(stage: &str, args: &[&str], cwd: &Path) -> Child {
    Command::new(bin(stage))
        .args(args)
        .current_dir(cwd)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("binary starts")
}

/// Names in `dir`, sorted.
fn names(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> =
        std::fs::read_dir(dir).unwrap().map(|e| e.unwrap().file_name().into_string().unwrap()).collect();
    v.sort();
    v
}

/// Whether `name` is the writer's temporary for one of `outputs` (`.NAME.XXXXXX.tmp`).
fn is_temporary_of(name: &str, outputs: &[&str]) -> bool {
    outputs.iter().any(|o| {
        name.strip_prefix(&format!(".{o}."))
            .and_then(|r| r.strip_suffix(".tmp"))
            .is_some_and(|m| m.len() == 6 && m.bytes().all(|b| b.is_ascii_alphanumeric()))
    })
}

struct KillReport {
    kills: usize,
    kept_previous: usize,
    completed: usize,
    temporaries_left: usize,
}

/// Runs `args` of `stage` (cwd `dir`, writing `outputs` into `dir/out`) killed at many
/// moments. Before each kill the outputs hold `previous` (what is there now); after it
/// every output must be byte-identical to `previous` or to `complete` (what an
/// uninterrupted run writes), and `out` must hold nothing else but the writer's
/// temporaries. Then an uninterrupted run must succeed, write `complete` and leave exactly
/// the expected files.
fn kill_repeatedly(stage: &str, args: &[&str], dir: &Path, outputs: &[&str]) -> KillReport {
    let out = dir.join("out");
    let expected_files = names(&out);
    let read = || -> Vec<Vec<u8>> { outputs.iter().map(|o| std::fs::read(out.join(o)).unwrap()).collect() };
    let previous = read();
    // An uninterrupted run: what it writes, and its time, which sets the kill moments.
    let t = Instant::now();
    let status = spawn(stage, args, dir).wait().unwrap();
    assert!(status.success());
    let full = t.elapsed();
    let complete = read();
    assert_eq!(names(&out), expected_files);
    assert!(previous.iter().zip(&complete).any(|(p, c)| p != c), "the new run must write different bytes");
    let mut report = KillReport { kills: 0, kept_previous: 0, completed: 0, temporaries_left: 0 };
    // Fixed fractions of the run, then kills 0, 1 and 4 ms after the last archive's
    // temporary appears (mid-write: its checksum pass and write take milliseconds).
    let moments: Vec<(Option<f64>, u64)> = [0.0, 0.1, 0.25, 0.4, 0.55, 0.7, 0.85, 0.95, 1.2]
        .into_iter()
        .map(|f| (Some(f), 0))
        .chain([0, 1, 4, 0].into_iter().map(|ms| (None, ms)))
        .collect();
    let watched = format!(".{}.", outputs.last().unwrap());
    for (fraction, after_ms) in moments {
        for (o, p) in outputs.iter().zip(&previous) {
            std::fs::write(out.join(o), p).unwrap();
        }
        let mut child = spawn(stage, args, dir);
        match fraction {
            Some(f) => std::thread::sleep(full.mul_f64(f)),
            None => {
                // Poll for the temporary of the last output.
                while child.try_wait().unwrap().is_none() && !names(&out).iter().any(|n| n.starts_with(&watched)) {
                    std::thread::sleep(Duration::from_micros(200));
                }
                std::thread::sleep(Duration::from_millis(after_ms));
            }
        }
        let _ = child.kill(); // SIGKILL; fails only if it already exited
        child.wait().unwrap();
        report.kills += 1;
        for ((o, p), c) in outputs.iter().zip(&previous).zip(&complete) {
            let now = std::fs::read(out.join(o)).unwrap_or_else(|e| panic!("{o} is gone after a kill: {e}"));
            if now == *p {
                report.kept_previous += 1;
            } else if now == *c {
                report.completed += 1;
            } else {
                panic!(
                    "{o}: after a kill at {fraction:?}/{after_ms} ms it is neither the previous nor the new archive"
                );
            }
        }
        for n in names(&out) {
            if !expected_files.contains(&n) {
                assert!(is_temporary_of(&n, outputs), "unexpected file {n} after a kill");
                report.temporaries_left += 1;
            }
        }
    }
    // The next run removes whatever the killed ones left and writes the new archives.
    let status = spawn(stage, args, dir).wait().unwrap();
    assert!(status.success());
    assert_eq!(names(&out), expected_files, "files left after a run that followed the kills");
    for (o, c) in outputs.iter().zip(&complete) {
        assert!(std::fs::read(out.join(o)).unwrap() == *c, "{o} differs from an uninterrupted run's");
    }
    report
}

#[test]
fn a_killed_stage_leaves_the_previous_archive_and_nothing_a_later_run_trips_over() {
    let d = tempfile::tempdir().unwrap();
    let dir = d.path();
    // Large enough that writing the archives takes milliseconds (about 10 MB each).
    cornell(dir, "[bake]\nsurfel_count = 200000\nlight_samples = 1\nsky_samples = 0\n");
    ok("surfelize", &["scene/scene.toml", "-o", "out", "-q"], dir);
    ok("bake-direct", &["out", "-q"], dir);
    ok("build-tree", &["out", "-q"], dir);

    // build-tree with other parameters (a different tree.pbgi), then surfelize with
    // another seed (the same scene.pbgi, different surfels.pbgi).
    let r = kill_repeatedly("build-tree", &["out", "--leaf-size", "4", "-q"], dir, &["tree.pbgi"]);
    println!(
        "build-tree: {} kills; tree.pbgi kept {} times, complete {} times; \
         {} temporaries left, all removed by the next run",
        r.kills, r.kept_previous, r.completed, r.temporaries_left
    );
    assert!(r.temporaries_left > 0, "no kill landed while tree.pbgi was being written");
    assert!(r.kept_previous > 0);

    let outputs = ["scene.pbgi", "surfels.pbgi"];
    let r = kill_repeatedly("surfelize", &["scene/scene.toml", "--seed", "7", "-o", "out", "-q"], dir, &outputs);
    println!(
        "surfelize: {} kills; archives kept {} times, complete {} times; \
         {} temporaries left, all removed by the next run",
        r.kills, r.kept_previous, r.completed, r.temporaries_left
    );
    assert!(r.temporaries_left > 0, "no kill landed while surfels.pbgi was being written");

    // Downstream stages accept what the interrupted-then-rerun pipeline holds.
    ok("bake-direct", &["out", "-q"], dir);
    ok("build-tree", &["out", "-q"], dir);
    let r =
        run("pbgi-dump", &["--check", "out/scene.pbgi", "out/surfels.pbgi", "out/direct.pbgi", "out/tree.pbgi"], dir);
    assert_eq!(r.status, 0, "{}", r.stderr);
}

/// The whole pipeline of the scene in `root/scene` into `root/out`, relative paths only
/// (the archives record their inputs' paths as given).
fn pipeline(root: &Path) {
    ok("surfelize", &["scene/scene.toml", "-o", "out", "-q"], root);
    ok("bake-direct", &["out", "-q"], root);
    ok("build-tree", &["out", "-q"], root);
    ok("gather", &["out", "--shots", "scene/shots.toml", "-o", "out", "-q"], root);
}

const SHOTS: &str = "[[shot]]\nname = \"front\"\neye = [0, 0, 3.9]\ntarget = [0, 0, 0]\nfov = 39.3\n\
width = 32\nheight = 24\nspp = 1\n";

/// Every output but the stats (which hold timings), by name.
fn outputs(root: &Path) -> Vec<(PathBuf, Vec<u8>)> {
    let out = root.join("out");
    files_under(&out)
        .into_iter()
        .filter(|p| !p.to_string_lossy().ends_with(".stats.json"))
        .map(|p| (p.strip_prefix(&out).unwrap().to_owned(), std::fs::read(&p).unwrap()))
        .collect()
}

#[test]
fn parallel_renders_of_different_scenes_match_sequential_ones() {
    let d = tempfile::tempdir().unwrap();
    let extra_a = "[bake]\nsurfel_count = 4000\nlight_samples = 4\n";
    // Another scene: the box moved and its red wall blue, more surfels.
    let extra_b = "translate = [0.1, -0.05, 0]\n[materials.red]\nkind = \"diffuse\"\nreflectance = [0.1, 0.2, 0.7]\n\
                   [bake]\nsurfel_count = 5000\nlight_samples = 4\n";
    let roots: Vec<PathBuf> = ["seq-a", "seq-b", "par-a", "par-b"].iter().map(|n| d.path().join(n)).collect();
    for (root, extra) in roots.iter().zip([extra_a, extra_b, extra_a, extra_b]) {
        cornell(root, extra);
        write(&root.join("scene"), "shots.toml", SHOTS);
    }
    let t = Instant::now();
    pipeline(&roots[0]);
    pipeline(&roots[1]);
    let sequential = t.elapsed();
    let t = Instant::now();
    std::thread::scope(|s| {
        let a = s.spawn(|| pipeline(&roots[2]));
        let b = s.spawn(|| pipeline(&roots[3]));
        a.join().unwrap();
        b.join().unwrap();
    });
    let parallel = t.elapsed();
    println!(
        "two pipelines: {:.2} s one after the other, {:.2} s in parallel",
        sequential.as_secs_f64(),
        parallel.as_secs_f64()
    );
    let (seq_a, seq_b, par_a, par_b) = (outputs(&roots[0]), outputs(&roots[1]), outputs(&roots[2]), outputs(&roots[3]));
    let names = |o: &[(PathBuf, Vec<u8>)]| o.iter().map(|(p, _)| p.display().to_string()).collect::<Vec<_>>();
    assert_eq!(
        names(&seq_a),
        ["direct.pbgi", "front.exr", "front.png", "scene.pbgi", "surfels.pbgi", "tree.pbgi"],
        "outputs of one pipeline"
    );
    for (seq, par, which) in [(&seq_a, &par_a, "a"), (&seq_b, &par_b, "b")] {
        assert_eq!(names(seq), names(par));
        for ((name, s), (_, p)) in seq.iter().zip(par.iter()) {
            assert!(s == p, "scene {which}: {} differs between the parallel and the sequential run", name.display());
        }
    }
    for ((name, a), (_, b)) in seq_a.iter().zip(&seq_b) {
        assert!(a != b, "{}: the two scenes give the same bytes, so the test shows nothing", name.display());
    }
}
